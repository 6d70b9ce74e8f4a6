"""Volume geometry honoured everywhere: oblique, anisotropic, flipped (left-handed) axes, LPS files.

The phantom's teeth are the known anatomical points: the same analytic anatomy is sampled on
differently oriented grids, and each tooth centre must appear where the section's mapping says
its point is, to half a pixel, whatever the grid, in memory and through files and the CLI.
"""

import json

import numpy as np
import pytest
import SimpleITK as sitk

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.cli.Cli import main
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsLib import Phantom
from CurvedSectionsLib.Phantom import makePhantom, sampleAnatomy, tissueHu, toothHu
from CurvedSectionsLib.sampling.Sampling import INTERPOLATION_MODES, applyHomogeneous
from sectionKinds import alongCurveAxis, assertSectionInvariants, cliArguments, computeSection

LPS_FROM_RAS = np.diag([-1.0, -1.0, 1.0])
TEETH_BOX_RAS = np.array([[-50.0, 2.0, 121.0], [50.0, 72.0, 149.0]])  # the dental arch and its 14 teeth
STEP_MM = 0.5
HALF_WIDTH_MM = 14.0


def rotationAbout(axis, angleDeg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.deg2rad(angleDeg)
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


GEOMETRIES = {
    "axis-aligned RAS": (np.eye(3), (1.0, 1.0, 1.0)),
    "oblique and anisotropic": (rotationAbout([1, 2, 3], 30), (0.8, 1.3, 1.7)),
    # Columns of the direction matrix: i toward L, j toward I, k toward A: left-handed, negative cosines.
    "flipped left-handed axes": (np.array([[-1.0, 0, 0], [0, 0, 1], [0, -1, 0]]), (1.2, 0.9, 1.1)),
}


def anatomyVolume(direction, spacing):
    """The phantom's anatomy sampled at the voxel centres of a grid with these axes covering the teeth."""
    spacing = np.asarray(spacing, float)
    corners = np.array([np.where(bits, TEETH_BOX_RAS[1], TEETH_BOX_RAS[0]) for bits in np.ndindex(2, 2, 2)])
    along = corners @ direction  # coordinates along the (orthonormal) grid axes
    low = along.min(axis=0)
    dimensions = np.ceil((along.max(axis=0) - low) / spacing).astype(int) + 1
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = direction * spacing
    ijkToRas[:3, 3] = direction @ low + [0.3, -0.2, 0.1]  # not on a round number
    k, j, i = np.meshgrid(*[np.arange(n) for n in dimensions[::-1]], indexing="ij")
    centres_RAS = applyHomogeneous(ijkToRas, np.stack([i, j, k], axis=-1).astype(float))
    return np.rint(sampleAnatomy(centres_RAS)).astype(np.int16), ijkToRas


def writeLpsNrrd(path, array_KJI, ijkToRas):
    """An NRRD written by SimpleITK itself: LPS physical space, direction and origin set directly."""
    image = sitk.GetImageFromArray(array_KJI)
    spacing = np.linalg.norm(ijkToRas[:3, :3], axis=0)
    image.SetSpacing(spacing.tolist())
    image.SetDirection((LPS_FROM_RAS @ ijkToRas[:3, :3] / spacing).ravel().tolist())
    image.SetOrigin((LPS_FROM_RAS @ ijkToRas[:3, 3]).tolist())
    sitk.WriteImage(image, str(path))


def writeLpsCurve(path, points_RAS):
    """A minimal Slicer markups curve file in LPS, written by hand."""
    controlPoints = [{"position": (LPS_FROM_RAS @ point).tolist()} for point in points_RAS]
    path.write_text(json.dumps({"markups": [{"type": "Curve", "coordinateSystem": "LPS",
                                             "controlPoints": controlPoints}]}))


def pixelOf(mapping_RAS, point_RAS):
    """Continuous (column, row) of the surface point nearest point_RAS, by local inversion of the mapping."""
    distances = np.linalg.norm(mapping_RAS - point_RAS, axis=-1)
    row, column = np.unravel_index(np.nanargmin(distances), distances.shape)
    row, column = min(row, mapping_RAS.shape[0] - 2), min(column, mapping_RAS.shape[1] - 2)
    origin = mapping_RAS[row, column]
    axes = np.column_stack([mapping_RAS[row, column + 1] - origin, mapping_RAS[row + 1, column] - origin])
    offset = np.linalg.lstsq(axes, point_RAS - origin, rcond=None)[0]
    return np.array([column, row]) + offset


def toothCentroid(image, expectedPixel, stepMm, alongArchAxis):
    """(column, row) centroid of the tooth pixels (above half contrast) in a window around a pixel:
    4 mm either way along the arch (neighbouring teeth are 5.4 mm away), 11 mm across it."""
    halfRows, halfColumns = (int(4.0 / stepMm), int(11.0 / stepMm))[::1 if alongArchAxis == 0 else -1]
    column, row = np.rint(expectedPixel).astype(int)
    window = image[row - halfRows:row + halfRows + 1, column - halfColumns:column + halfColumns + 1]
    rows, columns = np.nonzero(window > (toothHu + tissueHu) / 2)
    return np.array([columns.mean() + column - halfColumns, rows.mean() + row - halfRows])


def assertTeethWhereTheMappingSaysTheyAre(kind, image, mapping_RAS, toothCentres_RAS):
    """Each tooth's centroid in the image is on the pixel the mapping gives its centre (ruled: the flattening is
    an isometry) or, free-form, on the centroid of the tooth in the anatomy sampled exactly at the mapped points:
    that flattening keeps distances along its lines only and bends the 18 mm tall teeth, whose centroids then
    move up to 1.4 pixels off their centres' pixels, the same way whatever the volume."""
    axis = alongCurveAxis(kind)
    if kind == "freeform":
        truth = np.full(image.shape, np.nan)
        covered = np.all(np.isfinite(mapping_RAS), axis=-1)
        truth[covered] = sampleAnatomy(mapping_RAS[covered])
    errors = []
    for centre in toothCentres_RAS:
        expected = pixelOf(mapping_RAS, centre)
        if kind == "freeform":
            expected = toothCentroid(truth, expected, STEP_MM, axis)
        errors.append(np.linalg.norm(toothCentroid(image, expected, STEP_MM, axis) - expected))
    assert max(errors) < 0.5, f"tooth offsets in pixels: {np.round(errors, 2)}"


@pytest.fixture(scope="module")
def teeth():
    """Tooth centres, and control points of the arch extended past the last teeth (so all show whole)."""
    toothCentres = makePhantom(spacingMm=4.0).toothCenters_RAS  # only the analytic landmarks are used
    x = np.linspace(-44.0, 44.0, 9)
    archPoints = np.column_stack([x, Phantom.dentalArchApexYMm - x ** 2 / Phantom.dentalArchCurvatureMm,
                                  np.full_like(x, Phantom.dentalArchZMm)])
    return toothCentres, archPoints


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_each_tooth_lands_on_the_pixel_its_mapping_names_whatever_the_volume_axes(
        geometry, section_kind, a_scene, teeth):
    toothCentres, archPoints = teeth
    array, ijkToRas = anatomyVolume(*GEOMETRIES[geometry])
    volume = addVolumeFromArray(a_scene, array, ijkToRas, geometry)
    curve = addCurve(a_scene, archPoints, "arch")
    result = computeSection(section_kind, a_scene, volume, [curve], STEP_MM, HALF_WIDTH_MM, "linear")
    assertSectionInvariants(result, volume)
    assertTeethWhereTheMappingSaysTheyAre(section_kind, result.image, result.mapping_RAS, toothCentres)


def test_each_tooth_lands_on_its_pixel_from_lps_files_read_into_a_ras_scene_and_through_the_cli(
        section_kind, tmp_path, teeth):
    toothCentres, archPoints = teeth
    flipped, spacing = GEOMETRIES["flipped left-handed axes"]
    array, ijkToRas = anatomyVolume(flipped @ rotationAbout([0, 1, 1], 20), spacing)  # oblique as well
    writeLpsNrrd(tmp_path / "teeth.nrrd", array, ijkToRas)
    writeLpsCurve(tmp_path / "arch.mrk.json", archPoints)
    header = (tmp_path / "teeth.nrrd").read_bytes().split(b"\n\n")[0].decode()
    assert "space: left-posterior-superior" in header and "(-" in header  # negative direction cosines

    scene = createScene()
    volume = FileIO.readVolume(scene, str(tmp_path / "teeth.nrrd"))
    curve = FileIO.readCurve(scene, str(tmp_path / "arch.mrk.json"))
    np.testing.assert_allclose(curve.GetNthControlPointPositionWorld(0), archPoints[0], atol=1e-12)
    result = computeSection(section_kind, scene, volume, [curve], STEP_MM, HALF_WIDTH_MM, "linear")
    assertTeethWhereTheMappingSaysTheyAre(section_kind, result.image, result.mapping_RAS, toothCentres)

    out = tmp_path / "out"
    assert main(cliArguments(section_kind, [tmp_path / "arch.mrk.json"], STEP_MM, HALF_WIDTH_MM)
                + ["--volume", str(tmp_path / "teeth.nrrd"), "--out", str(out)]) == 0
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "flattened.nrrd")))[0]
    mapping_RAS = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mapping.nrrd")))[0] @ LPS_FROM_RAS
    assertTeethWhereTheMappingSaysTheyAre(section_kind, image, mapping_RAS, toothCentres)
    np.testing.assert_allclose(mapping_RAS, result.mapping_RAS, rtol=0, atol=1e-9)  # the same section


@pytest.mark.parametrize("interpolation", INTERPOLATION_MODES)
def test_through_the_cli_a_pixel_mapped_to_a_voxel_centre_of_an_lps_file_has_that_voxels_value(
        interpolation, tmp_path):
    # An oblique volume (rotated about S, flipped i axis, non-zero origin) in LPS, written by SimpleITK.
    # A straight curve along i through voxel centres gets the documented ruling toward S = +k, and with
    # the step equal to the spacing along i and k every pixel is mapped to a voxel centre.
    angle = np.deg2rad(35)
    direction_RAS = np.array([[-np.cos(angle), -np.sin(angle), 0], [-np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    spacing = np.array([1.5, 2.0, 1.5])
    ijkToRas = np.eye(4)
    ijkToRas[:3, :3] = direction_RAS * spacing
    ijkToRas[:3, 3] = [31.7, -12.2, 58.9]
    array = np.random.default_rng(11).integers(-1000, 3000, size=(9, 5, 14)).astype(np.int16)
    writeLpsNrrd(tmp_path / "volume.nrrd", array, ijkToRas)
    ends_RAS = applyHomogeneous(ijkToRas, np.array([[0.0, 2, 4], [13.0, 2, 4]]))
    writeLpsCurve(tmp_path / "line.mrk.json", ends_RAS)

    out = tmp_path / "out"
    assert main(["ruled", "--volume", str(tmp_path / "volume.nrrd"), "--curve", str(tmp_path / "line.mrk.json"),
                 "--step", "1.5", "--half-width", "6", "--interpolation", interpolation, "--out", str(out)]) == 0
    image = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "flattened.nrrd")))[0]
    mask = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mask.nrrd")))[0].astype(bool)
    mapping_LPS = sitk.GetArrayFromImage(sitk.ReadImage(str(out / "mapping.nrrd")))[0]
    # ITK's own geometry of the file, independent of the library's: the continuous index of each point.
    reference = sitk.ReadImage(str(tmp_path / "volume.nrrd"))
    checked = 0
    for row, column in zip(*np.nonzero(mask)):
        index = np.array(reference.TransformPhysicalPointToContinuousIndex(mapping_LPS[row, column].tolist()))
        # A voxel centre, up to the single precision in which Slicer keeps curve points.
        np.testing.assert_allclose(index, np.rint(index), atol=1e-5)
        i, j, k = np.rint(index).astype(int)
        assert image[row, column] == pytest.approx(array[k, j, i], abs=0.1)  # voxels differ by up to 4000
        checked += 1
    assert checked == 14 * 9  # all of the plane j = 2 (rows past the last slice are outside)
