"""A section none of whose pixels samples the volume is refused by the library itself (not only by the
command line and the web app), with the scene left as it was; a section partly outside is computed."""

import numpy as np
import pytest

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve
from conftest import nodeCount
from sectionKinds import boundaryCurves, computeSection


def test_a_section_entirely_outside_the_volume_is_refused_and_the_scene_is_unchanged(
        section_kind, a_scene, a_phantom_volume_node, a_small_phantom):
    far = addCurve(a_scene, a_small_phantom.aortaControlPoints_RAS + [600.0, 0.0, 0.0], "Far")
    curves = boundaryCurves(section_kind, a_scene, [far])
    before = nodeCount(a_scene)
    with pytest.raises(CurvedSectionsError, match=r"entirely outside the volume Phantom: no pixel of it samples "
                                                  r"the volume; place curve (Far|Far below)"):
        computeSection(section_kind, a_scene, a_phantom_volume_node, curves)
    assert nodeCount(a_scene) == before


def test_a_section_partly_outside_the_volume_is_computed_with_its_outside_masked(
        section_kind, a_scene, a_phantom_volume_node, a_small_phantom):
    volumeNode = a_phantom_volume_node
    bounds = np.zeros(6)
    volumeNode.GetRASBounds(bounds)
    points = a_small_phantom.aortaControlPoints_RAS.copy()
    # Moved right so that the curve's right half leaves the volume.
    points[:, 0] += bounds[1] - np.median(points[:, 0])
    curves = boundaryCurves(section_kind, a_scene, [addCurve(a_scene, points, "Half out")])
    result = computeSection(section_kind, a_scene, volumeNode, curves)
    assert 0.1 < result.insideMask.mean() < 0.9
