"""Shared fixtures: real MRML scenes from slicer-core, the project's phantom, the real CT data."""

from pathlib import Path

import numpy as np
import pytest

from CurvedSectionsLib.compute import Backend
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, addVolumeFromArray, createScene
from CurvedSectionsLib.Phantom import makePhantom
from sectionKinds import SECTION_KINDS

REAL_DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "ts_aorta_cta"


@pytest.fixture(autouse=True)
def theDefaultBackendAfterEachTest():
    """A test that turns the compiled kernels on or off (Backend.setCompiled) leaves the default behind it."""
    yield
    Backend.setCompiled(None)


@pytest.fixture
def compiledSwitch():
    """compiledSwitch(enabled): the compiled kernels on (where available) or off for the rest of the test
    (Backend.setCompiled), back to the default afterwards."""
    yield Backend.setCompiled
    Backend.setCompiled(None)


@pytest.fixture(scope="session")
def a_small_phantom():
    """The phantom on 2 mm voxels (under a second to build)."""
    return makePhantom(spacingMm=2.0)


@pytest.fixture
def a_scene():
    return createScene()


@pytest.fixture
def a_phantom_volume_node(a_scene, a_small_phantom):
    return addVolumeFromArray(a_scene, a_small_phantom.array_KJI, a_small_phantom.ijkToRas, "Phantom")


@pytest.fixture
def an_aorta_curve_node(a_scene, a_small_phantom):
    return addCurve(a_scene, a_small_phantom.aortaControlPoints_RAS, "Aorta")


@pytest.fixture(params=SECTION_KINDS)
def section_kind(request):
    """Each kind of section: "ruled" and "freeform" (see sectionKinds.py)."""
    return request.param


@pytest.fixture(scope="session")
def real_data_dir():
    if not (REAL_DATA_DIR / "ct_cropped.nii.gz").exists():
        pytest.skip(f"real CT angiogram not found in {REAL_DATA_DIR}")
    return REAL_DATA_DIR


def nodeCount(scene) -> int:
    return scene.GetNumberOfNodes()


def arrayChecksum(array) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()
