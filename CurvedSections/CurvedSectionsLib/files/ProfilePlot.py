"""lumen-profile.png: lumen area and diameters against arc length, drawn with VTK's charts (vtkChartXY) off screen.

VTK is already a dependency (and in Slicer), so the plot needs no plotting package. Without an X display the chart is
drawn in an EGL render window (VTK's wheels carry it), as VTK would fall back to after a warning.
"""

from __future__ import annotations

import os

import numpy as np
import vtk
from vtk.util import numpy_support

from CurvedSectionsLib.Errors import CurvedSectionsError

PLOT_SIZE = (1000, 600)
SERIES = (  # (column, label, colour, right axis)
    ("lumenAreaMm2", "area (mm2)", (31, 119, 180), False),
    ("minDiameterMm", "min diameter (mm)", (44, 160, 44), True),
    ("equivalentDiameterMm", "equivalent diameter (mm)", (255, 127, 14), True),
    ("maxDiameterMm", "max diameter (mm)", (214, 39, 40), True),
)


def _renderWindow():
    if not os.environ.get("DISPLAY") and hasattr(vtk, "vtkEGLRenderWindow"):
        return vtk.vtkEGLRenderWindow()
    return vtk.vtkRenderWindow()


def _column(name: str, values) -> vtk.vtkFloatArray:
    array = numpy_support.numpy_to_vtk(np.ascontiguousarray(values, dtype=np.float32), deep=True)
    array.SetName(name)
    return array


def profilePicture(arcLengthsMm, columns: dict, title: str) -> np.ndarray:
    """(rows, columns, 3) uint8: the chart of the lumen columns (see SERIES) against arc length; row 0 at the
    bottom, as FileIO.writePng takes it."""
    table = vtk.vtkTable()
    table.AddColumn(_column("arcLengthMm", arcLengthsMm))
    for name, *_ in SERIES:
        table.AddColumn(_column(name, columns[name]))
    view = vtk.vtkContextView()
    window = _renderWindow()
    window.SetOffScreenRendering(1)
    view.SetRenderWindow(window)
    window.SetSize(*PLOT_SIZE)
    view.GetRenderer().SetBackground(1.0, 1.0, 1.0)
    chart = vtk.vtkChartXY()
    view.GetScene().AddItem(chart)
    chart.SetTitle(title)
    chart.GetTitleProperties().SetFontSize(16)
    chart.SetShowLegend(True)
    chart.GetLegend().SetHorizontalAlignment(vtk.vtkChartLegend.RIGHT)
    chart.GetLegend().SetVerticalAlignment(vtk.vtkChartLegend.TOP)
    for index, (name, label, colour, rightAxis) in enumerate(SERIES, start=1):
        line = chart.AddPlot(vtk.vtkChart.LINE)
        line.SetInputData(table, 0, index)
        line.SetLabel(label)
        line.SetColor(*colour, 255)
        line.SetWidth(2.0)
        if rightAxis:
            chart.SetPlotCorner(line, 1)
    chart.GetAxis(vtk.vtkAxis.BOTTOM).SetTitle("arc length along the curve (mm)")
    chart.GetAxis(vtk.vtkAxis.LEFT).SetTitle("lumen area (mm2)")
    chart.GetAxis(vtk.vtkAxis.RIGHT).SetTitle("diameter (mm)")
    for axis in (vtk.vtkAxis.LEFT, vtk.vtkAxis.RIGHT):
        values = np.concatenate([np.asarray(columns[name], float) for name, *_, right in SERIES
                                 if right == (axis == vtk.vtkAxis.RIGHT)])
        values = values[np.isfinite(values)]
        chart.GetAxis(axis).SetBehavior(vtk.vtkAxis.FIXED)
        chart.GetAxis(axis).SetRange(0.0, float(values.max()) * 1.1 if len(values) and values.max() > 0 else 1.0)
    window.Render()
    capture = vtk.vtkWindowToImageFilter()
    capture.SetInput(window)
    capture.ReadFrontBufferOff()
    capture.Update()
    image = capture.GetOutput()
    width, height, _ = image.GetDimensions()
    pixels = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars())
    window.Finalize()
    if pixels is None or pixels.size != width * height * pixels.reshape(width * height, -1).shape[1]:
        raise CurvedSectionsError("the lumen profile plot could not be drawn (no off-screen rendering)")
    return pixels.reshape(height, width, -1)[..., :3].copy()
