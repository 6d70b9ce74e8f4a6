"""Centerlines of the real CT angiogram's masks in ../shared/data/ts_aorta_cta (skipped where it is absent), and
beside vmtk's where the vmtk environment of tools/compareVmtkCenterline.py exists (make bench creates it)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import slicer
from scipy import ndimage

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.Logic import RuledSectionParameters, SectionLogic
from CurvedSectionsLib.mrml.MrmlAdapters import createScene, worldToIjkMatrix
from CurvedSectionsLib.sampling.Sampling import applyHomogeneous, sampleArray
from CurvedSectionsLib.segmentation import Masks
from CurvedSectionsLib.segmentation.CenterlineCurves import curveFromSegmentation
from CurvedSectionsLib.segmentation.Centerline import computeCenterline
from test_RealData import aortaCentroidPath_IJK

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def insideFraction(mask, points_RAS):
    ijk = applyHomogeneous(np.linalg.inv(mask.ijkToRas), points_RAS)
    return float(np.mean(ndimage.map_coordinates(mask.array_KJI.astype(np.float32), ijk[:, ::-1].T, order=1) >= 0.5))


def test_the_aorta_centerline_runs_inside_the_aorta_as_long_as_its_slice_centroids(real_data_dir):
    mask = Masks.readLabelMask(str(real_data_dir / "aorta.nii.gz"))
    result = computeCenterline(mask.array_KJI, mask.ijkToRas, name="aorta")
    assert insideFraction(mask, result.main.points_RAS) >= 0.99
    centroids_RAS = applyHomogeneous(mask.ijkToRas, aortaCentroidPath_IJK(mask.array_KJI))
    centroidsLength = np.sum(np.linalg.norm(np.diff(centroids_RAS, axis=0), axis=1))
    assert result.main.lengthMm == pytest.approx(centroidsLength, rel=0.10)
    # The median inscribed radius against the radius of a tube of the mask's volume and the curve's length.
    equivalentRadius = np.sqrt(Masks.maskVolumeMl(mask) * 1000 / (np.pi * result.main.lengthMm))
    assert np.median(result.main.radiiMm) == pytest.approx(equivalentRadius, rel=0.25)
    # Without --from/--to it starts at the superior end (the ascending aorta, whose top is above the descending's cut).
    assert result.main.points_RAS[0, 2] > result.main.points_RAS[-1, 2]


def test_a_ruled_section_along_the_true_lumen_centerline_keeps_the_contrast_lumen_on_its_directrix(real_data_dir):
    scene = createScene()
    ct = FileIO.readVolume(scene, str(real_data_dir / "ct_cropped.nii.gz"), "CT")
    trueLumen = FileIO.readVolume(scene, str(real_data_dir / "aorta_true_lumen.nii.gz"), "lumen", labelmap=True)
    curveNode, centerline = curveFromSegmentation(scene, str(real_data_dir / "aorta_true_lumen.nii.gz"), ct)
    assert centerline.main.lengthMm > 250  # ascending, arch and descending
    result = SectionLogic(scene).computeRuledSection(
        ct, curveNode, RuledSectionParameters(halfWidthMm=20, stepMm=1.0, interpolation="linear"))
    columns = np.arange(result.image.shape[1])
    rows = np.rint(result.grid.directrixRows).astype(int)
    inLumen, _ = sampleArray(slicer.util.arrayFromVolume(trueLumen), applyHomogeneous(
        worldToIjkMatrix(trueLumen), result.mapping_RAS[rows, columns]), "nearest", outputDtype=None)
    assert inLumen.mean() >= 0.95
    assert np.mean(result.image[rows, columns] > 300) >= 0.95  # contrast-enhanced blood along the whole directrix


def test_the_aorta_centerline_is_within_1_5_mm_of_vmtks_and_as_long(real_data_dir):
    spec = importlib.util.spec_from_file_location("compareVmtkCenterline", TOOLS / "compareVmtkCenterline.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    python = tool.existingVmtkPython()
    if python is None:
        pytest.skip("no vmtk environment (make bench creates .vmtk-venv; or set VMTK_VENV)")
    figures = tool.compare(str(real_data_dir / "aorta.nii.gz"), python)
    assert figures["meanDistanceToVmtkMm"] <= 1.5 and figures["meanDistanceFromVmtkMm"] <= 1.5
    assert figures["oursLengthMm"] == pytest.approx(figures["vmtkLengthMm"], rel=0.10)
