"""The real CT angiogram in ../shared/data/ts_aorta_cta (skipped where it is absent)."""

import numpy as np
import pytest
import slicer
from scipy import ndimage

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.Logic import SectionLogic, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, ijkToRasMatrix, worldToIjkMatrix
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous, sampleArray


def aortaCentroidPath_IJK(mask_KJI, everySlices=3):
    """Centroids of the aorta mask slice by slice, ordered ascending -> arch -> descending.

    Below the arch an axial slice cuts the aorta twice (ascending and descending parts); at the arch
    once. The two chains are followed from the top of the two-part slices down, the arch is one
    point: the centroid of the mask above the two-part slices.
    """
    ascending, descending = [], []
    twoPartSlices = []
    for k in range(mask_KJI.shape[0]):
        labels, count = ndimage.label(mask_KJI[k])
        if count == 0:
            continue
        sizes = ndimage.sum(mask_KJI[k], labels, range(1, count + 1))
        order = np.argsort(sizes)[::-1]
        centroids = [np.array(ndimage.center_of_mass(mask_KJI[k], labels, index + 1))[::-1] for index in order[:2]]
        parts = [np.array([c[0], c[1], k]) for c, size in zip(centroids, sizes[order[:2]]) if size > 30]
        if len(parts) == 2:
            twoPartSlices.append(k)
            ascending.append(parts)
        elif parts:
            descending.append((k, parts[0]))
    topOfTwoParts = max(twoPartSlices)
    # Tell the chains apart at the top two-part slice by their continuity downward.
    chainA, chainB = [ascending[-1][0]], [ascending[-1][1]]
    for parts in reversed(ascending[:-1]):
        first, second = parts
        if np.linalg.norm(first - chainA[-1]) + np.linalg.norm(second - chainB[-1]) > \
                np.linalg.norm(second - chainA[-1]) + np.linalg.norm(first - chainB[-1]):
            first, second = second, first
        chainA.append(first)
        chainB.append(second)
    lowSingle = [point for k, point in descending if k < min(twoPartSlices)]
    # The single-part slices below the two-part ones continue the descending aorta.
    if lowSingle and np.linalg.norm(chainA[-1] - lowSingle[-1]) < np.linalg.norm(chainB[-1] - lowSingle[-1]):
        chainA, chainB = chainB, chainA
    archRegion = np.argwhere(mask_KJI[topOfTwoParts + 1:]) + [topOfTwoParts + 1, 0, 0]
    archPoint = archRegion.mean(axis=0)[::-1]
    path = chainA[::-1][::everySlices] + [archPoint] + chainB[::everySlices] + lowSingle[::-1][::everySlices]
    return np.array(path, dtype=float)


@pytest.fixture(scope="module")
def ct_scene(real_data_dir):
    from CurvedSectionsLib.mrml.MrmlAdapters import createScene

    scene = createScene()
    ct = FileIO.readVolume(scene, str(real_data_dir / "ct_cropped.nii.gz"), "CT")
    aorta = FileIO.readVolume(scene, str(real_data_dir / "aorta.nii.gz"), "aorta", labelmap=True)
    trueLumen = FileIO.readVolume(scene, str(real_data_dir / "aorta_true_lumen.nii.gz"), "trueLumen", labelmap=True)
    scene.trueLumenNode = trueLumen
    return scene, ct, aorta


def test_section_along_the_real_aorta_keeps_the_directrix_inside_the_aorta_mask(ct_scene):
    scene, ct, aorta = ct_scene
    mask = slicer.util.arrayFromVolume(aorta) > 0
    path_IJK = aortaCentroidPath_IJK(mask)
    path_RAS = applyHomogeneous(ijkToRasMatrix(aorta), path_IJK)
    curve = addCurve(scene, path_RAS, "AortaCentroids")
    result = SectionLogic(scene).computeRuledSection(
        ct, curve, RuledSectionParameters(halfWidthMm=40, stepMm=1.0, interpolation="linear"))
    assert result.curveLengthMm > 250  # ascending, arch and descending aorta
    columns = np.arange(result.image.shape[1])
    directrix_RAS = result.mapping_RAS[np.rint(result.grid.directrixRows).astype(int), columns]
    inMask, _ = sampleArray(mask.astype(np.uint8), applyHomogeneous(worldToIjkMatrix(aorta), directrix_RAS),
                            "nearest", outputDtype=None)
    assert inMask.mean() >= 0.9
    # Where the directrix is in the aorta the flattened CT shows contrast-enhanced blood.
    values = result.image[np.rint(result.grid.directrixRows).astype(int), columns]
    assert np.median(values[inMask.astype(bool)]) > 200


def acrossMaskCurve_IJK(sliceMask, k, sliceTrueLumen):
    """A straight curve across the largest part of a mask slice through its centroid and the centroid of
    the true lumen (as a reader would click it across both lumens), from one side of the mask to the other."""
    labels, count = ndimage.label(sliceMask)
    sizes = ndimage.sum(sliceMask, labels, range(1, count + 1))
    part = labels == 1 + int(np.argmax(sizes))
    centre = np.argwhere(part)[:, ::-1].mean(axis=0)  # (i, j)
    lumen = np.argwhere(part & sliceTrueLumen)[:, ::-1]
    direction = lumen.mean(axis=0) - centre if len(lumen) else np.array([1.0, 0.0])
    direction /= np.linalg.norm(direction)
    steps = np.arange(-60, 60.01, 0.25)
    samples = centre + steps[:, None] * direction
    inside = part[np.clip(np.rint(samples[:, 1]).astype(int), 0, part.shape[0] - 1),
                  np.clip(np.rint(samples[:, 0]).astype(int), 0, part.shape[1] - 1)]
    first, last = np.flatnonzero(inside)[[0, -1]]
    return np.array([[*samples[first], k], [*samples[last], k]])


def test_free_form_surface_across_the_real_aorta_lies_inside_the_mask(ct_scene):
    from CurvedSectionsLib.Logic import FreeformSectionParameters

    scene, ct, aorta = ct_scene
    mask = slicer.util.arrayFromVolume(aorta) > 0
    trueLumen = slicer.util.arrayFromVolume(scene.trueLumenNode) > 0
    ijkToRas = ijkToRasMatrix(aorta)
    # Axial slices through the descending aorta (the lower part of the volume holds only it).
    curves = [addCurve(scene, applyHomogeneous(ijkToRas, acrossMaskCurve_IJK(mask[k], k, trueLumen[k])), f"slice{k}")
              for k in (6, 22, 38, 54, 70)]
    result = SectionLogic(scene).computeFreeformSection(ct, curves, FreeformSectionParameters(stepMm=1.0))
    inMask, _ = sampleArray(mask.astype(np.uint8), applyHomogeneous(worldToIjkMatrix(aorta), result.grid.points_RAS),
                            "nearest", outputDtype=None)
    assert inMask.mean() >= 0.8
    # Where the surface crosses the contrast-filled true lumen of the dissection, it is bright.
    inTrueLumen, _ = sampleArray(trueLumen.astype(np.uint8), applyHomogeneous(
        worldToIjkMatrix(scene.trueLumenNode), result.grid.points_RAS), "nearest", outputDtype=None)
    assert inTrueLumen.mean() > 0.1
    assert np.median(result.texture[inTrueLumen.astype(bool)]) > 300
    # The flattening: the pixels on the flattened reference curve map back inside the aorta.
    from CurvedSectionsLib.geometry.flattening.Flatten import REFERENCE_CURVE_LABEL

    onReference = result.gridLabels == REFERENCE_CURVE_LABEL
    referenceInMask, _ = sampleArray(mask.astype(np.uint8), applyHomogeneous(
        worldToIjkMatrix(aorta), result.mapping_RAS[onReference]), "nearest", outputDtype=None)
    assert referenceInMask.mean() >= 0.95
    # The distortion overlay shows where the angles are kept: at M_0 (column 0 of C'_u0), where the flattening
    # keeps the angle between C_u0 and the line; away from it the lines stay parallel in the image while the
    # planes' cuts turn on the surface, so the angular distortion grows (README, the flattening).
    from CurvedSectionsLib.views import WidgetSupport
    from CurvedSectionsLib.geometry.Distortion import OVERLAY_UNCOVERED

    overlay = WidgetSupport.updateDistortionOverlay(scene, result.outputs.distortionVolumeNode, "angularDistortion")
    values = slicer.util.arrayFromVolume(overlay)[0]
    shown = values != OVERLAY_UNCOVERED
    assert np.array_equal(shown, np.isfinite(result.distortion[..., 1])) and shown.sum() > 1000
    rowsOfReference = np.flatnonzero(onReference[:, 0] & shown[:, 0])
    assert rowsOfReference.size and values[rowsOfReference, 0].min() < 1.02
    # measured: 1.010 at M_0, median 1.37, 95th percentile 1.59
    assert np.median(values[shown]) > 1.05 and np.percentile(values[shown], 95) > 1.2


def test_free_form_section_of_the_real_ct_reports_its_coverage_at_least_the_former_default(ct_scene):
    from CurvedSectionsLib.geometry.CoonsMesh import gridAreaMm2
    from CurvedSectionsLib.geometry.flattening import Coverage
    from CurvedSectionsLib.geometry.flattening.Flatten import flattenSurface
    from CurvedSectionsLib.Logic import FreeformSectionParameters

    scene, ct, aorta = ct_scene
    mask = slicer.util.arrayFromVolume(aorta) > 0
    trueLumen = slicer.util.arrayFromVolume(scene.trueLumenNode) > 0
    ijkToRas = ijkToRasMatrix(aorta)
    curves = [addCurve(scene, applyHomogeneous(ijkToRas, acrossMaskCurve_IJK(mask[k], k, trueLumen[k])), f"cov{k}")
              for k in (6, 22, 38, 54, 70)]
    logic = SectionLogic(scene)
    result = logic.computeFreeformSection(ct, curves, FreeformSectionParameters(stepMm=1.0))
    summary = result.summary()
    former = flattenSurface(result.surface, 0.5, None, 1.0)  # the former default: C_u0's main axis
    formerCoverage = Coverage.coverage(former, gridAreaMm2(result.grid.points_RAS))
    assert summary["coverage"] == pytest.approx(result.coverage) and summary["coverage"] >= formerCoverage - 1e-9
    assert summary["coverage"] > 0.5 and summary["planeNormalChoice"].startswith("automatic:")
    assert (summary["coverage"] < Coverage.LOW_COVERAGE) == any("shows only" in w for w in summary["warnings"])
    print(f"real CT coverage {summary['coverage']:.3f} (former default {formerCoverage:.3f}): "
          f"{summary['planeNormalChoice']}")
    # A control point dragged 15 mm (a preview, then the full section on release) keeps the orientation's kind
    position = np.array(curves[2].GetNthControlPointPosition(0))
    curves[2].SetNthControlPointPosition(0, *(position + [15.0, 0.0, 0.0]))
    kind = logic._orientationChoices[tuple(node.GetID() for node in curves)][0]
    for preview in (True, False):
        moved = logic.computeFreeformSection(ct, curves, FreeformSectionParameters(stepMm=1.0, preview=preview))
        assert logic._orientationChoices[tuple(node.GetID() for node in curves)][0] == kind
        assert moved.flattening.planeNormal_RAS @ result.flattening.planeNormal_RAS > 0.99
        assert moved.coverage > summary["coverage"] - 0.1
