"""Renders the catalog screenshot's view offscreen from a demo output folder (the phantom). Screenshots/1.png itself
is made from the real CT by tools/makeFigures.py, with the README's figures.

    .venv/bin/curved-sections demo --out /tmp/demo-shot --spacing 2
    .venv/bin/python tools/makeScreenshot.py /tmp/demo-shot /tmp/demo-shot/screenshot.png

Left: the ruled section along the phantom aorta in 3D, textured with the sampled intensities (grey),
with the aorta curve as a tube and the vertebrae for context. Right: the same section flattened.
Everything is in the files' LPS coordinates.
"""

import json
import sys
from pathlib import Path

import numpy as np
import SimpleITK as sitk
import vtk
from vtk.util import numpy_support

BACKGROUND_TOP = (0.46, 0.46, 0.58)  # Slicer's 3D view gradient
BACKGROUND_BOTTOM = (0.11, 0.11, 0.16)
CURVE_COLOR = (1.0, 0.55, 0.1)


# A soft-tissue window (W 500, L 90): tissue mid grey, contrast-filled lumen white, air black.
GREY_RANGE_HU = (-160.0, 340.0)


def greyLookupTable(low, high):
    table = vtk.vtkLookupTable()
    table.SetRange(low, high)
    table.SetSaturationRange(0, 0)
    table.SetHueRange(0, 0)
    table.SetValueRange(0, 1)
    table.Build()
    return table


def imageToLps(image):
    """vtkImageData in voxel units and the 4x4 index-to-LPS matrix of a SimpleITK image."""
    array = sitk.GetArrayFromImage(image).astype(np.float32)
    data = vtk.vtkImageData()
    data.SetDimensions(array.shape[2], array.shape[1], array.shape[0])
    data.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array.ravel(), deep=True))
    matrix = np.eye(4)
    matrix[:3, :3] = np.array(image.GetDirection()).reshape(3, 3) * np.array(image.GetSpacing())
    matrix[:3, 3] = image.GetOrigin()
    transform = vtk.vtkTransform()
    transform.SetMatrix(matrix.ravel().tolist())
    return data, transform


def curveTube(markupsPath, radiusMm):
    markups = json.loads(Path(markupsPath).read_text())["markups"][0]
    assert markups["coordinateSystem"] == "LPS"
    points = vtk.vtkPoints()
    for point in markups["controlPoints"]:
        points.InsertNextPoint(point["position"])
    spline = vtk.vtkParametricSpline()
    spline.SetPoints(points)
    source = vtk.vtkParametricFunctionSource()
    source.SetParametricFunction(spline)
    source.SetUResolution(400)
    tube = vtk.vtkTubeFilter()
    tube.SetInputConnection(source.GetOutputPort())
    tube.SetRadius(radiusMm)
    tube.SetNumberOfSides(24)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(tube.GetOutputPort())
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(CURVE_COLOR)
    return actor


def surfaceActor(surfacePath):
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(surfacePath))
    reader.Update()
    polyData = reader.GetOutput()
    low, high = GREY_RANGE_HU
    polyData.GetPointData().SetActiveScalars("Intensity")
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputData(polyData)
    mapper.SetLookupTable(greyLookupTable(low, high))
    mapper.SetScalarRange(low, high)
    mapper.ScalarVisibilityOn()
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetAmbient(0.3)
    actor.GetProperty().SetDiffuse(0.6)
    return actor


def boneActor(phantomPath, thresholdHu=500.0):
    data, indexToLps = imageToLps(sitk.ReadImage(str(phantomPath)))
    surface = vtk.vtkFlyingEdges3D()
    surface.SetInputData(data)
    surface.SetValue(0, thresholdHu)
    # Keep the vertebrae, drop the teeth (they sit above the rest in the phantom).
    clip = vtk.vtkClipPolyData()
    placed = vtk.vtkTransformPolyDataFilter()
    placed.SetInputConnection(surface.GetOutputPort())
    placed.SetTransform(indexToLps)
    plane = vtk.vtkPlane()
    plane.SetOrigin(0, 0, 60)
    plane.SetNormal(0, 0, -1)
    clip.SetInputConnection(placed.GetOutputPort())
    clip.SetClipFunction(plane)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(clip.GetOutputPort())
    mapper.ScalarVisibilityOff()
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(0.95, 0.9, 0.8)
    actor.GetProperty().SetOpacity(0.35)
    return actor


def flattenedActor(sectionDir, stepMm=1.0, offsetMm=(0.0, 0.0)):
    """The flattened image in mm (pixel (i, j) at offsetMm + stepMm * (i, j)), off-surface pixels dark."""
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(sectionDir / "flattened.nrrd")))[0].astype(float)
    mask = sitk.GetArrayFromImage(sitk.ReadImage(str(sectionDir / "mask.nrrd")))[0] > 0
    low, high = GREY_RANGE_HU
    grey = np.clip((image - low) / (high - low), 0, 1)
    rgb = np.repeat((grey * 255).astype(np.uint8)[..., None], 3, axis=2)
    rgb[~mask] = (np.array(BACKGROUND_BOTTOM) * 255).astype(np.uint8)
    rows, columns = image.shape
    data = vtk.vtkImageData()
    data.SetDimensions(columns, rows, 1)
    scalars = numpy_support.numpy_to_vtk(rgb.reshape(-1, 3), deep=True)
    scalars.SetNumberOfComponents(3)
    data.GetPointData().SetScalars(scalars)
    data.SetSpacing(stepMm, stepMm, 1.0)
    data.SetOrigin(offsetMm[0], offsetMm[1], 0.0)
    actor = vtk.vtkImageActor()
    actor.GetMapper().SetInputData(data)
    actor.InterpolateOff()
    return actor, columns * stepMm, rows * stepMm


def label(text, x, y, size=20, world=False):
    """Text at viewport pixel (x, y), or at world point (x, y, 0)."""
    actor = vtk.vtkTextActor()
    actor.SetInput(text)
    actor.GetTextProperty().SetFontSize(size)
    actor.GetTextProperty().SetColor(1, 1, 1)
    actor.GetTextProperty().SetFontFamilyToArial()
    if world:
        actor.GetPositionCoordinate().SetCoordinateSystemToWorld()
        actor.GetPositionCoordinate().SetValue(x, y, 0)
    else:
        actor.SetPosition(x, y)
    return actor


def scaleBar(renderer, columns, lengthMm=50.0):
    """A bar lengthMm long (pixels are 1 mm in the demo's aorta section) under the image."""
    points = vtk.vtkPoints()
    points.InsertNextPoint(columns - lengthMm - 5, -6, 0)
    points.InsertNextPoint(columns - 5, -6, 0)
    line = vtk.vtkLineSource()
    line.SetPoints(points)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(line.GetOutputPort())
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(1, 1, 1)
    actor.GetProperty().SetLineWidth(3)
    renderer.AddActor(actor)


def main(demoDir, outPath, width=1400, height=640):
    demoDir = Path(demoDir)
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetSize(width, height)
    window.SetMultiSamples(8)

    threeD = vtk.vtkRenderer()
    threeD.SetViewport(0.0, 0.0, 0.5, 1.0)
    threeD.GradientBackgroundOn()
    threeD.SetBackground(BACKGROUND_BOTTOM)
    threeD.SetBackground2(BACKGROUND_TOP)
    threeD.AddActor(surfaceActor(demoDir / "aorta" / "surface.vtk"))
    threeD.AddActor(curveTube(demoDir / "aorta-curve.mrk.json", 2.0))
    threeD.AddActor(boneActor(demoDir / "phantom.nrrd"))
    threeD.AddViewProp(label("Ruled section along the aorta, textured with the CT", 20, height - 40))
    window.AddRenderer(threeD)
    camera = threeD.GetActiveCamera()
    threeD.ResetCamera()
    focal = np.array(camera.GetFocalPoint())
    # Face-on: along the arch's second axis (PCA b, roughly right-anterior), tilted toward the rulings.
    axes = json.loads((demoDir / "aorta" / "report.json").read_text())["pcaAxes_LPS"]
    direction = 1.0 * np.array(axes["b"]) + 0.45 * np.array(axes["c"]) + 0.1 * np.array(axes["a"])
    camera.SetPosition(*(focal + 520 * direction / np.linalg.norm(direction)))
    camera.SetViewUp(0, 0, 1)
    threeD.ResetCameraClippingRange()
    camera.Zoom(1.25)

    flat = vtk.vtkRenderer()
    flat.SetViewport(0.5, 0.0, 1.0, 1.0)
    flat.SetBackground(BACKGROUND_BOTTOM)
    actor, columns, rows = flattenedActor(demoDir / "aorta")
    flat.AddActor(actor)
    scaleBar(flat, columns)
    flat.AddViewProp(label("Flattened: distances on it are true mm on the surface", 20, height - 40))
    flat.AddViewProp(label("50 mm", columns - 45, -20, 16, world=True))
    dentalStepMm = json.loads((demoDir / "dental" / "report.json").read_text())["spacingMm"][0]
    dental, dentalColumns, dentalRows = flattenedActor(demoDir / "dental", dentalStepMm, (0.0, -40.0 - 50.0))
    flat.AddActor(dental)
    flat.AddViewProp(label("Panoramic section of the dental arch", 0, -40 - 50 + dentalRows + 4, 16, world=True))
    flat.AddViewProp(label("Aorta", 0, rows + 4, 16, world=True))
    rows = rows + 90  # the camera frames both images
    window.AddRenderer(flat)
    flat.ResetCamera()
    flatCamera = flat.GetActiveCamera()
    flatCamera.ParallelProjectionOn()
    flatCamera.SetParallelScale(0.5 * columns * height / (width / 2) * 1.08)
    centreY = rows / 2 - 90 - 4
    flatCamera.SetFocalPoint(columns / 2, centreY, 0)
    flatCamera.SetPosition(columns / 2, centreY, 1000)
    flat.ResetCameraClippingRange()

    window.Render()
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.ReadFrontBufferOff()
    grab.Update()
    writer = vtk.vtkPNGWriter()
    writer.SetFileName(str(outPath))
    writer.SetInputConnection(grab.GetOutputPort())
    writer.Write()
    print(f"{outPath}: {Path(outPath).stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main(*sys.argv[1:3])
