"""Makes the README's figures and the extension catalog's screenshot (Screenshots/1.png) from the real CT
angiogram of ../shared/data/ts_aorta_cta (TotalSegmentator's test data, CC BY 4.0), with the project's own
commands, rendered off screen with VTK.

    .venv/bin/python tools/makeFigures.py [DATA_DIR] [--out Screenshots] [--work DIR]

DATA_DIR holds ct_cropped.nii.gz and the masks aorta.nii.gz, brachiocephalic_trunk.nii.gz and
common_carotid_artery_left.nii.gz (default: ../shared/data/ts_aorta_cta beside the checkout). The sections are
computed by `curved-sections` (in this process, Cli.main) into the work folder (default: a temporary one, removed
at the end): the centerlines of the three masks (`centerline`), a thin ruled section and a 20 mm MIP slab along
the aorta (`ruled`), a free-form section of the ascending aorta and its two branches (`freeform`, boundary curves
across the vessels, built here from the centerlines) and cross-sections along the aorta with the aorta mask's
lumen profile (`cross-sections --segmentation`). Written into --out:

  1.png                       3D view of the ruled section along the aorta beside its flattened images
  aorta-ruled-mip.png         the flattened ruled section, thin and as a MIP slab showing the stent graft
  aorta-tree-freeform.png     the free-form section of the aorta tree in 3D, flattened, with its distortion overlay
  aorta-cross-sections.png    two cross-sections (stent graft; dissection) beside the lumen profile plot
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import SimpleITK as sitk
import vtk
from scipy import ndimage
from vtk.util import numpy_support

REPOSITORY = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPOSITORY / "CurvedSections"))

from CurvedSectionsLib.cli.Cli import main as curvedSections  # noqa: E402
from CurvedSectionsLib.files import FileIO  # noqa: E402
from CurvedSectionsLib.geometry.Distortion import OVERLAY_RANGES, overlayColourTable, overlayPicture  # noqa: E402
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene  # noqa: E402

DEFAULT_DATA = REPOSITORY.parent / "shared" / "data" / "ts_aorta_cta"
CT_FILE = "ct_cropped.nii.gz"
AORTA_MASK, BRANCH_MASKS = "aorta.nii.gz", ("brachiocephalic_trunk.nii.gz", "common_carotid_artery_left.nii.gz")
FALSE_LUMEN_MASK = "aorta_false_lumen.nii.gz"  # optional: picks the cross-section through the dissection
FIGURES = ("1.png", "aorta-ruled-mip.png", "aorta-tree-freeform.png", "aorta-cross-sections.png")
CREDIT = "CT angiogram: TotalSegmentator test data (Wasserthal et al. 2023, CC BY 4.0)"

RULED_OPTIONS = ["--half-width", "40", "--step", "0.75", "--interpolation", "linear"]
SLAB_MM = 20.0  # the stent graft's struts lie on the wall, up to about 10 mm off the section's middle
MIP_OPTIONS = ["--slab-mode", "max", "--slab-thickness", str(SLAB_MM), "--slab-samples", "41"]
CROSS_OPTIONS = ["--size", "60", "--step", "0.5", "--spacing", "2"]
STENT_HU = 1000.0  # the stent's struts in the MIP slab: above contrast (about 490 HU in the lumen)
METAL_HU = 1500.0  # metal in a thin plane: above contrast and most bone
STENT_SURFACE_HU = 900.0  # the stent graft in 3D: this iso-surface near the aorta mask (the struts' partial volume)
# Windows (HU): thin sections with the contrast-filled lumen bright and the thrombosed false lumen grey; the MIP
# with the lumen light grey and the stent's metal white; the cross-sections narrower (the true lumen is about
# 350 HU beyond the arch, the false lumen about 180), wider through the stent graft.
THIN_RANGE_HU, MIP_RANGE_HU, CROSS_RANGE_HU = (-160.0, 600.0), (-160.0, 1100.0), (-100.0, 450.0)
STENT_PLANE_RANGE_HU = (-160.0, 800.0)

BACKGROUND = (0.11, 0.11, 0.16)
BACKGROUND_TOP = (0.46, 0.46, 0.58)  # Slicer's 3D view gradient
AORTA_COLOUR, BRANCH_COLOUR, BOUNDARY_COLOUR = (1.0, 0.55, 0.1), (0.3, 0.8, 1.0), (1.0, 0.9, 0.2)
MASK_COLOUR = (255, 140, 30)
POSTER_LEVELS = 48  # values a colour channel in the PNG files (keeps each figure under 300 kB)
STENT_COLOUR = (0.95, 0.8, 0.4)
SCREENSHOT_VIEW_LPS = (0.8, -0.9, 0.3)  # the 3D view from the patient's left, in front, above
LPS = np.array([-1.0, -1.0, 1.0])  # LPS <-> RAS


# --- The sections, by the project's commands ----------------------------------------------------------------

def run(*arguments) -> None:
    arguments = [str(argument) for argument in arguments] + ["--overwrite"]  # the work folder is the script's
    if curvedSections(arguments) != 0:
        raise RuntimeError("curved-sections " + " ".join(arguments) + " failed")


def controlPoints_LPS(path: Path) -> np.ndarray:
    markups = json.loads(Path(path).read_text())["markups"][0]
    assert markups["coordinateSystem"] == "LPS"
    return np.array([point["position"] for point in markups["controlPoints"]], dtype=float)


def resampled(points: np.ndarray, count: int = 400) -> np.ndarray:
    """count points evenly along the polyline through points."""
    distances = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    along = np.linspace(0.0, distances[-1], count)
    return np.stack([np.interp(along, distances, points[:, axis]) for axis in range(3)], axis=1)


TRUNK_HEIGHTS_MM, BRANCH_HEIGHTS_MM = (670.0, 700.0, 725.0), (745.0, 753.0, 761.0)  # S of the tree's curves (this CT)
TREE_CURVES = len(TRUNK_HEIGHTS_MM) + len(BRANCH_HEIGHTS_MM)


def treeBoundaryCurves_LPS(aorta_LPS, branches_LPS, trunkHeightsMm=TRUNK_HEIGHTS_MM,
                           branchHeightsMm=BRANCH_HEIGHTS_MM, halfWidthMm=28.0, overhangMm=14.0) -> list:
    """Boundary curves of a free-form section through the ascending aorta and its two branches (the paper's
    figure 8 turned to this anatomy: the branches leave the ascending aorta side by side, right and left): curves
    from the patient's right to the left, stacked upward: across the ascending aorta at the trunk heights (S, mm),
    then through both branches' centerlines at the branch heights, reaching overhangMm beyond them."""
    aorta = resampled(aorta_LPS)
    ascending = aorta[:int(np.argmax(aorta[:, 2]))]  # from the aortic root up to the top of the arch
    branches = [resampled(branch) for branch in branches_LPS]
    nearest = lambda line, height: line[np.argmin(np.abs(line[:, 2] - height))]  # noqa: E731
    right = np.array([-1.0, 0.0, 0.0])  # LPS: the patient's right is -L
    curves = [np.array([centre + halfWidthMm * right, centre, centre - halfWidthMm * right])
              for centre in (nearest(ascending, height) for height in trunkHeightsMm)]
    for height in branchHeightsMm:
        centres = np.array([nearest(branch, height) for branch in branches])
        outward = (centres[0] - centres[-1]) / np.linalg.norm(centres[0] - centres[-1])
        curves.append(np.vstack([centres[0] + overhangMm * outward, centres, centres[-1] - overhangMm * outward]))
    return curves


def computeSections(dataDir: Path, work: Path, reuse: bool = False) -> dict:
    """Runs the commands (not with reuse, where the work folder holds their outputs); returns the paths of what
    they wrote."""
    ct = dataDir / CT_FILE
    paths = {"ct": ct, "aortaMask": dataDir / AORTA_MASK, "aortaCurve": work / "aorta-centerline.mrk.json",
             "thin": work / "aorta-ruled", "mip": work / "aorta-ruled-mip", "tree": work / "aorta-tree",
             "cross": work / "aorta-cross-sections"}
    paths["branchCurves"] = [work / mask.replace(".nii.gz", "-centerline.mrk.json") for mask in BRANCH_MASKS]
    paths["treeCurves"] = [work / f"tree-curve-{index + 1}.mrk.json" for index in range(TREE_CURVES)]
    if reuse and (paths["cross"] / "report.json").exists():
        return paths
    run("centerline", "--segmentation", dataDir / AORTA_MASK, "--out", paths["aortaCurve"])
    for mask, path in zip(BRANCH_MASKS, paths["branchCurves"]):
        run("centerline", "--segmentation", dataDir / mask, "--out", path)
    run("ruled", "--volume", ct, "--curve", paths["aortaCurve"], *RULED_OPTIONS, "--out", paths["thin"])
    run("ruled", "--volume", ct, "--curve", paths["aortaCurve"], *RULED_OPTIONS, *MIP_OPTIONS, "--out", paths["mip"])
    scene = createScene()
    curves = treeBoundaryCurves_LPS(controlPoints_LPS(paths["aortaCurve"]),
                                    [controlPoints_LPS(path) for path in paths["branchCurves"]])
    for index, (curve, path) in enumerate(zip(curves, paths["treeCurves"], strict=True)):
        FileIO.writeCurve(str(path), addCurve(scene, curve * LPS, f"tree-{index + 1}"))
    run("freeform", "--volume", ct, *[item for path in paths["treeCurves"] for item in ("--curve", path)],
        "--step", "0.5", "--out", paths["tree"])
    run("cross-sections", "--volume", ct, "--curve", paths["aortaCurve"], "--segmentation", dataDir / AORTA_MASK,
        *CROSS_OPTIONS, "--out", paths["cross"])
    return paths


# --- Pictures: arrays (rows from the top, RGB uint8) and VTK renderings off screen ------------------------------

def grey(image: np.ndarray, valueRange) -> np.ndarray:
    low, high = valueRange
    values = np.clip((np.nan_to_num(image, nan=low) - low) / (high - low), 0.0, 1.0)
    return np.repeat(np.rint(values * 255).astype(np.uint8)[..., None], 3, axis=2)


def flattenedPicture(sectionDir: Path, valueRange, scale: float) -> np.ndarray:
    """The flattened image of a section folder, rows from the top (positive side up), off-surface dark."""
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(sectionDir / "flattened.nrrd")))[0].astype(float)
    mask = sitk.GetArrayFromImage(sitk.ReadImage(str(sectionDir / "mask.nrrd")))[0] > 0
    rgb = grey(image, valueRange)
    rgb[~mask] = np.rint(np.array(BACKGROUND) * 255).astype(np.uint8)
    return zoomed(rgb[::-1], scale)


def zoomed(rgb: np.ndarray, scale: float, order: int = 1) -> np.ndarray:
    return np.clip(ndimage.zoom(rgb.astype(float), (scale, scale, 1), order=order), 0, 255).astype(np.uint8)


def rgbRows(image) -> np.ndarray:
    columns, rows, _ = image.GetDimensions()
    pixels = numpy_support.vtk_to_numpy(image.GetPointData().GetScalars()).reshape(rows, columns, -1)
    return np.ascontiguousarray(pixels[::-1, :, :3])  # top row first: VTK's row 0 is the bottom one


def readPng(path: Path) -> np.ndarray:
    reader = vtk.vtkPNGReader()
    reader.SetFileName(str(path))
    reader.Update()
    return rgbRows(reader.GetOutput())


def grab(window) -> np.ndarray:
    window.Render()
    grabber = vtk.vtkWindowToImageFilter()
    grabber.SetInput(window)
    grabber.ReadFrontBufferOff()
    grabber.Update()
    return rgbRows(grabber.GetOutput())


class Canvas:
    """A figure: pictures pasted at pixel places (x, y from the top left), text drawn by VTK."""

    def __init__(self, width: int, height: int, background=BACKGROUND):
        self.pixels = np.empty((height, width, 3), np.uint8)
        self.pixels[:] = np.rint(np.array(background) * 255).astype(np.uint8)
        self.texts = []

    def paste(self, picture: np.ndarray, x: int, y: int) -> None:
        rows, columns = picture.shape[:2]
        self.pixels[y:y + rows, x:x + columns] = picture

    def text(self, text: str, x: int, y: int, size: int = 18, colour=(1, 1, 1), bold: bool = False) -> None:
        """text with its top left at pixel (x, y)."""
        self.texts.append((text, x, y, size, colour, bold))

    def line(self, x0: int, x1: int, y: int, width: int = 3, colour=(255, 255, 255)) -> None:
        self.pixels[y:y + width, x0:x1] = colour

    def write(self, path: Path) -> None:
        height, width = self.pixels.shape[:2]
        window = offscreenWindow(width, height)
        renderer = vtk.vtkRenderer()
        data = vtk.vtkImageData()
        data.SetDimensions(width, height, 1)
        scalars = numpy_support.numpy_to_vtk(self.pixels[::-1].reshape(-1, 3).copy(), deep=True)
        data.GetPointData().SetScalars(scalars)
        actor = vtk.vtkImageActor()
        actor.GetMapper().SetInputData(data)
        actor.InterpolateOff()
        renderer.AddActor(actor)
        for text, x, y, size, colour, bold in self.texts:
            actor = vtk.vtkTextActor()
            actor.SetInput(text)
            properties = actor.GetTextProperty()
            properties.SetFontSize(size)
            properties.SetColor(*colour)
            properties.SetFontFamilyToArial()
            properties.SetBold(bold)
            properties.SetVerticalJustificationToTop()
            actor.SetPosition(x, height - y)
            renderer.AddViewProp(actor)
        window.AddRenderer(renderer)
        camera = renderer.GetActiveCamera()
        camera.ParallelProjectionOn()
        camera.SetFocalPoint((width - 1) / 2, (height - 1) / 2, 0)
        camera.SetPosition((width - 1) / 2, (height - 1) / 2, 1000)
        camera.SetParallelScale(height / 2)
        renderer.ResetCameraClippingRange()
        FileIO.writePng(str(path), posterized(grab(window))[::-1])
        print(f"{path}: {width} x {height} pixels, {Path(path).stat().st_size / 1024:.0f} kB")


def posterized(pixels: np.ndarray, levels: int = POSTER_LEVELS) -> np.ndarray:
    """The picture with levels values a channel (evenly from 0 to 255): smaller PNG files, a difference not seen."""
    return np.rint(np.rint(pixels / 255.0 * (levels - 1)) * (255.0 / (levels - 1))).astype(np.uint8)


def offscreenWindow(width: int, height: int):
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetSize(width, height)
    window.SetMultiSamples(8)
    return window


def lookupTable(valueRange):
    table = vtk.vtkLookupTable()
    table.SetRange(*valueRange)
    table.SetSaturationRange(0, 0)
    table.SetHueRange(0, 0)
    table.SetValueRange(0, 1)
    table.Build()
    return table


def texturedSurface(surfacePath: Path, valueRange):
    """surface.vtk of a section, coloured by its sampled intensities (point data Intensity)."""
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(surfacePath))
    reader.Update()
    polyData = reader.GetOutput()
    polyData.GetPointData().SetActiveScalars("Intensity")
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputData(polyData)
    mapper.SetLookupTable(lookupTable(valueRange))
    mapper.SetScalarRange(*valueRange)
    mapper.ScalarVisibilityOn()
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetAmbient(0.35)
    actor.GetProperty().SetDiffuse(0.6)
    return actor


def tube(points_LPS: np.ndarray, radiusMm: float, colour, smooth: bool = True):
    points = vtk.vtkPoints()
    for point in points_LPS:
        points.InsertNextPoint(*point)
    if smooth:
        spline = vtk.vtkParametricSpline()
        spline.SetPoints(points)
        source = vtk.vtkParametricFunctionSource()
        source.SetParametricFunction(spline)
        source.SetUResolution(400)
        source.Update()
        line = source.GetOutput()
    else:
        line = vtk.vtkPolyData()
        line.SetPoints(points)
        cells = vtk.vtkCellArray()
        cells.InsertNextCell(len(points_LPS), list(range(len(points_LPS))))
        line.SetLines(cells)
    filter = vtk.vtkTubeFilter()
    filter.SetInputData(line)
    filter.SetRadius(radiusMm)
    filter.SetNumberOfSides(20)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(filter.GetOutputPort())
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(*colour)
    return actor


def isoSurface(imagePath: Path, thresholdHu: float, colour, opacity: float, withinMaskPath: Path | None = None):
    """A surface at thresholdHu of a volume, in LPS (within 3 voxels of a mask's, where given: the stent graft)."""
    image = sitk.ReadImage(str(imagePath))
    array = sitk.GetArrayFromImage(image).astype(np.float32)
    if withinMaskPath is not None:
        within = ndimage.binary_dilation(sitk.GetArrayFromImage(sitk.ReadImage(str(withinMaskPath))) > 0, iterations=3)
        array[~within] = array.min()
    data = vtk.vtkImageData()
    data.SetDimensions(array.shape[2], array.shape[1], array.shape[0])
    data.GetPointData().SetScalars(numpy_support.numpy_to_vtk(array.ravel(), deep=True))
    surface = vtk.vtkFlyingEdges3D()
    surface.SetInputData(data)
    surface.SetValue(0, thresholdHu)
    matrix = np.eye(4)
    matrix[:3, :3] = np.array(image.GetDirection()).reshape(3, 3) * np.array(image.GetSpacing())
    matrix[:3, 3] = image.GetOrigin()
    transform = vtk.vtkTransform()
    transform.SetMatrix(matrix.ravel().tolist())
    placed = vtk.vtkTransformPolyDataFilter()
    placed.SetInputConnection(surface.GetOutputPort())
    placed.SetTransform(transform)
    mapper = vtk.vtkPolyDataMapper()
    mapper.SetInputConnection(placed.GetOutputPort())
    mapper.ScalarVisibilityOff()
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(*colour)
    actor.GetProperty().SetOpacity(opacity)
    return actor


def render3d(actors, width: int, height: int, viewDirection_LPS, zoom: float = 1.0,
             viewUp_LPS=(0.0, 0.0, 1.0), framed=None) -> np.ndarray:
    """The actors seen from viewDirection (camera at focal point + distance * direction), Slicer's background;
    the camera frames the actor framed (default: all)."""
    window = offscreenWindow(width, height)
    renderer = vtk.vtkRenderer()
    renderer.GradientBackgroundOn()
    renderer.SetBackground(*BACKGROUND)
    renderer.SetBackground2(*BACKGROUND_TOP)
    for actor in actors:
        renderer.AddActor(actor)
    window.AddRenderer(renderer)
    bounds = framed.GetBounds() if framed is not None else None
    renderer.ResetCamera(*([bounds] if bounds else []))
    camera = renderer.GetActiveCamera()
    focal = np.array(camera.GetFocalPoint())
    distance = camera.GetDistance()
    direction = np.asarray(viewDirection_LPS, dtype=float)
    camera.SetPosition(*(focal + distance * direction / np.linalg.norm(direction)))
    camera.SetViewUp(*viewUp_LPS)
    renderer.ResetCamera(*([bounds] if bounds else []))
    camera.Zoom(zoom)
    renderer.ResetCameraClippingRange()
    return grab(window)


# --- The figures --------------------------------------------------------------------------------------------

def stentColumns(mipDir: Path) -> tuple[int, int] | None:
    """The first and last column of the flattened MIP where the slab holds metal (STENT_HU) near the curve: the
    longest run of such columns, gaps under 10 columns closed."""
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(mipDir / "flattened.nrrd")))[0]
    report = json.loads((mipDir / "report.json").read_text())
    first, last = (int(round(row)) for row in report["directrixRowRange"])
    middle = (first + last) // 2
    metal = (image[max(middle - 25, 0):middle + 25] > STENT_HU).sum(axis=0) >= 3
    metal = ndimage.binary_closing(metal, np.ones(10, bool))
    runs, count = ndimage.label(metal)
    if count == 0:
        return None
    longest = 1 + int(np.argmax(ndimage.sum(metal, runs, range(1, count + 1))))
    columns = np.flatnonzero(runs == longest)
    return int(columns[0]), int(columns[-1])


def scaleBar(canvas: Canvas, xRight: int, y: int, pixelsPerMm: float, lengthMm: float = 50.0) -> None:
    length = int(round(lengthMm * pixelsPerMm))
    canvas.line(xRight - length, xRight, y)
    canvas.text(f"{lengthMm:.0f} mm", xRight - length, y + 6, 15)


def ruledFigure(paths: dict, outPath: Path) -> None:
    """The flattened ruled section along the aorta: thin, and as a MIP slab with the stent graft."""
    scale = 2.0
    stepMm = json.loads((paths["mip"] / "report.json").read_text())["spacingMm"][0]
    thin = flattenedPicture(paths["thin"], THIN_RANGE_HU, scale)
    mip = flattenedPicture(paths["mip"], MIP_RANGE_HU, scale)
    margin, titleHeight = 20, 34
    width, rows = thin.shape[1] + 2 * margin, thin.shape[0]
    canvas = Canvas(width, 2 * (rows + titleHeight) + 110)
    canvas.text("Ruled section along the aorta centerline, flattened: thin section (ascending aorta left, "
                "descending right)", margin, 8, 19, bold=True)
    canvas.paste(thin, margin, titleHeight)
    y = titleHeight + rows + 12
    canvas.text(f"The same section as a {SLAB_MM:.0f} mm maximum intensity slab: the stent graft's struts",
                margin, y, 19, bold=True)
    canvas.paste(mip, margin, y + titleHeight - 6)
    y += titleHeight - 6 + rows + 8
    stent = stentColumns(paths["mip"])
    if stent is not None:
        x0, x1 = (margin + int(round(column * scale)) for column in stent)
        canvas.line(x0, x1, y, 4, (255, 200, 60))
        lengthMm = (stent[1] - stent[0]) * stepMm
        canvas.text(f"stent graft: struts above {STENT_HU:.0f} HU in the slab over {lengthMm:.0f} mm",
                    x0, y + 8, 16, (1.0, 0.8, 0.25))
    scaleBar(canvas, width - margin, y, scale / stepMm)
    canvas.text(f"Rulings {float(RULED_OPTIONS[1]):.0f} mm each side of the curve, {stepMm} mm pixels; window "
                f"{THIN_RANGE_HU[0]:.0f} to {THIN_RANGE_HU[1]:.0f} HU (the slab: to {MIP_RANGE_HU[1]:.0f} HU).",
                margin, canvas.pixels.shape[0] - 48, 14, (0.75, 0.75, 0.8))
    canvas.text(CREDIT, margin, canvas.pixels.shape[0] - 26, 14, (0.75, 0.75, 0.8))
    canvas.write(outPath)


def screenshot(paths: dict, outPath: Path, width: int = 1400, height: int = 560) -> None:
    """The catalog's screenshot: the ruled section along the aorta in 3D, textured with the CT, and flattened."""
    curve = controlPoints_LPS(paths["aortaCurve"])
    actors = [texturedSurface(paths["thin"] / "surface.vtk", THIN_RANGE_HU), tube(curve, 1.5, AORTA_COLOUR),
              isoSurface(paths["ct"], STENT_SURFACE_HU, STENT_COLOUR, 1.0, paths["aortaMask"])]
    canvas = Canvas(width, height)
    canvas.paste(render3d(actors, width // 2, height - 44, SCREENSHOT_VIEW_LPS, 1.15), 0, 44)
    canvas.text("Ruled section along the aorta in 3D, textured with the CT; the stent graft in gold", 16, 12, 18)
    stepMm = json.loads((paths["mip"] / "report.json").read_text())["spacingMm"][0]
    scale = (width // 2 - 40) / sitk.ReadImage(str(paths["thin"] / "flattened.nrrd")).GetSize()[0]
    thin = flattenedPicture(paths["thin"], THIN_RANGE_HU, scale)
    mip = flattenedPicture(paths["mip"], MIP_RANGE_HU, scale)
    x, y = width // 2 + 20, 60
    canvas.text("Flattened: distances on it are true mm on the surface", x, 12, 20)
    canvas.text("thin section", x, y - 24, 16)
    canvas.paste(thin, x, y)
    y += thin.shape[0] + 40
    canvas.text(f"{SLAB_MM:.0f} mm MIP slab: the stent graft", x, y - 24, 16)
    canvas.paste(mip, x, y)
    scaleBar(canvas, width - 20, y + mip.shape[0] + 14, scale / stepMm)
    canvas.text(CREDIT, x, height - 26, 14, (0.75, 0.75, 0.8))
    canvas.write(outPath)


def treeFigure(paths: dict, outPath: Path, height: int = 640) -> None:
    """The free-form section of the ascending aorta and its branches: 3D, flattened, distortion overlay."""
    report = json.loads((paths["tree"] / "report.json").read_text())
    stepMm = report["spacingMm"][0]
    curves = [controlPoints_LPS(path) for path in paths["treeCurves"]]
    surface = texturedSurface(paths["tree"] / "surface.vtk", THIN_RANGE_HU)
    actors = [surface, tube(controlPoints_LPS(paths["aortaCurve"]), 1.0, AORTA_COLOUR)]
    actors += [tube(controlPoints_LPS(path), 1.0, BRANCH_COLOUR) for path in paths["branchCurves"]]
    actors += [tube(curve, 0.6, BOUNDARY_COLOUR, smooth=False) for curve in curves]
    threeD = render3d(actors, 480, height - 60, (0.15, -1.0, 0.25), 1.0, framed=surface)
    # The flattened image turned a quarter: the reference curve (its columns) runs upward, from the aortic root.
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(paths["tree"] / "flattened.nrrd")))[0].astype(float)
    mask = sitk.GetArrayFromImage(sitk.ReadImage(str(paths["tree"] / "mask.nrrd")))[0] > 0
    distortion = sitk.GetArrayFromImage(sitk.ReadImage(str(paths["tree"] / "distortion.nrrd")))[0]
    flat = grey(image, THIN_RANGE_HU)
    overlay = overlayPicture(flat[..., 0], distortion.astype(float), "angularDistortion")
    background = np.rint(np.array(BACKGROUND) * 255).astype(np.uint8)
    flat[~mask], overlay[~mask] = background, background
    turn = lambda picture: np.rot90(picture[::-1], 1)  # noqa: E731  (rows from the top, then columns upward)
    scale = (height - 190) / image.shape[1]
    flat, overlay = zoomed(turn(flat), scale), zoomed(turn(overlay), scale, order=0)
    width = 480 + 2 * flat.shape[1] + 200
    canvas = Canvas(width, height)
    canvas.paste(threeD, 0, 50)
    canvas.text("Free-form section of the ascending aorta and its branches", 16, 10, 20, bold=True)
    canvas.text("orange: aorta centerline; blue: branch centerlines; yellow: the boundary curves", 16, 36, 14)
    x = 500
    canvas.text("flattened", x, 60, 16)
    canvas.paste(flat, x, 86)
    canvas.text("its angular distortion (largest / smallest stretch)", x + flat.shape[1] + 20, 60, 16)
    canvas.paste(overlay, x + flat.shape[1] + 20, 86)
    scaleBar(canvas, x + flat.shape[1], 86 + flat.shape[0] + 10, scale / stepMm, 20.0)
    colourBar(canvas, x + 2 * flat.shape[1] + 50, 86, flat.shape[0], OVERLAY_RANGES["angularDistortion"])
    summary = report["distortion"]["angularDistortion"]
    y = 86 + flat.shape[0] + 34
    canvas.text("the ascending aorta runs upward; at the top the brachiocephalic trunk (left) and the left common "
                "carotid artery (right)", x, y, 14)
    canvas.text(f"coverage {report['coverage']:.0%}; angular distortion: mean {summary['overall']['mean']:.2f}, "
                f"95th percentile {summary['overall']['p95']:.2f}", x, y + 20, 14)
    canvas.text(CREDIT, x, y + 44, 14, (0.75, 0.75, 0.8))
    canvas.write(outPath)


def colourBar(canvas: Canvas, x: int, y: int, height: int, valueRange, barWidth: int = 22) -> None:
    """The overlay's colour scale, low at the bottom, with its end values (beyond them: the end colours)."""
    colours = np.rint(overlayColourTable()[::-1] * 255).astype(np.uint8)
    rows = colours[np.linspace(0, len(colours) - 1, height).round().astype(int)]
    canvas.paste(np.repeat(rows[:, None, :], barWidth, axis=1), x, y)
    low, high = valueRange
    for value in np.linspace(low, high, 6):
        row = y + int(round((high - value) / (high - low) * (height - 1)))
        canvas.line(x + barWidth, x + barWidth + 6, row, 2)
        canvas.text(f"{value:.1f}" + ("+" if value == high else ""), x + barWidth + 9, row - 8, 14)


def crossSectionPlanes(paths: dict, dataDir: Path, stack: np.ndarray, aorta: np.ndarray) -> list:
    """[(plane index, what it shows, its window)]: the plane with the most metal inside the aorta (the stent graft)
    and, where the data has the false lumen's mask, the plane beyond the stent where it is widest (the dissection);
    else the plane of the largest area."""
    metal = ((stack > METAL_HU) & ndimage.binary_dilation(aorta, iterations=2)).sum(axis=(1, 2))
    planes = [(int(np.argmax(metal)), "stent graft", STENT_PLANE_RANGE_HU)]
    falseLumen = dataDir / FALSE_LUMEN_MASK
    if falseLumen.exists():
        area = maskInPlanes(paths, falseLumen).sum(axis=(1, 2))
        area[metal > 0] = 0  # beyond the stent graft
        planes.append((int(np.argmax(area)), "true and false lumen", CROSS_RANGE_HU))
    else:
        rows = np.genfromtxt(paths["cross"] / "cross-sections.csv", delimiter=",", names=True)
        planes.append((int(np.nanargmax(rows["lumenAreaMm2"])), "largest area", CROSS_RANGE_HU))
    return planes


def maskInPlanes(paths: dict, maskPath: Path) -> np.ndarray:
    """A mask sampled (nearest) at the cross-sections' points (mapping.nrrd, LPS): (planes, rows, columns)."""
    mask = sitk.ReadImage(str(maskPath))
    mapping = sitk.GetArrayFromImage(sitk.ReadImage(str(paths["cross"] / "mapping.nrrd")))
    matrix = np.array(mask.GetDirection()).reshape(3, 3) * np.array(mask.GetSpacing())
    index_IJK = (mapping.reshape(-1, 3) - np.array(mask.GetOrigin())) @ np.linalg.inv(matrix).T
    values = ndimage.map_coordinates(sitk.GetArrayFromImage(mask), index_IJK[:, ::-1].T, order=0, cval=0)
    return values.reshape(mapping.shape[:3]) > 0


def crossSectionFigure(paths: dict, dataDir: Path, outPath: Path) -> None:
    """Two cross-sections with the aorta mask's outline, beside the lumen profile plot of the command."""
    stack = sitk.GetArrayFromImage(sitk.ReadImage(str(paths["cross"] / "cross-sections.nrrd"))).astype(float)
    report = json.loads((paths["cross"] / "report.json").read_text())
    rows = np.genfromtxt(paths["cross"] / "cross-sections.csv", delimiter=",", names=True)
    masks = maskInPlanes(paths, dataDir / AORTA_MASK)
    profile = readPng(paths["cross"] / "lumen-profile.png")
    scale, left = 2.2, 16
    sizeMm = float(CROSS_OPTIONS[1])
    plotX = left + int(round(stack.shape[2] * scale)) + 24
    side = int(round(stack.shape[1] * scale))
    canvas = Canvas(plotX + profile.shape[1] + 16, max(40 + profile.shape[0], 40 + 2 * (side + 52)) + 30)
    canvas.text("Cross-sections along the aorta (orange: the aorta mask's outline) and the lumen profile", left, 8,
                20, bold=True)
    y = 40
    for plane, what, valueRange in crossSectionPlanes(paths, dataDir, stack, masks):
        picture = zoomed(grey(stack[plane], valueRange), scale)
        outline = zoomed(masks[plane].astype(np.uint8)[..., None].repeat(3, axis=2), scale, order=0)[..., 0] > 0
        picture[outline & ~ndimage.binary_erosion(outline, iterations=2)] = MASK_COLOUR
        canvas.text(f"{what} at {rows['arcLengthMm'][plane]:.0f} mm", left, y, 15)
        canvas.text(f"area {rows['lumenAreaMm2'][plane]:.0f} mm2; window {valueRange[0]:.0f} to {valueRange[1]:.0f} HU",
                    left, y + 19, 13, (0.85, 0.85, 0.9))
        canvas.paste(picture[::-1], left, y + 42)  # the stack's row 0 at the bottom, as Slicer shows it
        y += picture.shape[0] + 52
    canvas.paste(profile, plotX, 40)
    canvas.text(f"Planes {sizeMm:.0f} mm wide, one every {report['spacingMm'][2]:.0f} mm; the lumen is the aorta "
                f"mask (true and false lumen). {CREDIT}", left, canvas.pixels.shape[0] - 26, 14, (0.75, 0.75, 0.8))
    canvas.write(outPath)


def makeFigures(dataDir: Path, outDir: Path, work: Path, reuse: bool = False) -> list:
    missing = [name for name in (CT_FILE, AORTA_MASK, *BRANCH_MASKS) if not (dataDir / name).exists()]
    if missing:
        raise FileNotFoundError(f"{dataDir} lacks {', '.join(missing)}")
    outDir.mkdir(parents=True, exist_ok=True)
    paths = computeSections(dataDir, work, reuse)
    outputs = [outDir / name for name in FIGURES]
    screenshot(paths, outputs[0])
    ruledFigure(paths, outputs[1])
    treeFigure(paths, outputs[2])
    crossSectionFigure(paths, dataDir, outputs[3])
    return outputs


def parseArguments(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("data", nargs="?", type=Path, default=DEFAULT_DATA,
                        help=f"folder of the CT and its masks (default {DEFAULT_DATA})")
    parser.add_argument("--out", type=Path, default=REPOSITORY / "Screenshots", help="where the figures go")
    parser.add_argument("--work", type=Path, help="keep the sections in this folder (default: a temporary one)")
    parser.add_argument("--reuse", action="store_true", help="take the sections the --work folder holds (to redraw)")
    return parser.parse_args(argv)


if __name__ == "__main__":
    arguments = parseArguments()
    work = arguments.work or Path(tempfile.mkdtemp(prefix="curved-sections-figures-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        makeFigures(arguments.data, arguments.out, work, arguments.reuse and arguments.work is not None)
    except FileNotFoundError as error:
        sys.exit(f"makeFigures: {error}")
    finally:
        if arguments.work is None:
            shutil.rmtree(work, ignore_errors=True)
