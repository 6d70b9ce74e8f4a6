"""The kinds of section that kind-independent tests run over, behind one call.

Only ruled sections exist now. Free-form (Coons) sections join by adding their name to SECTION_KINDS
and a branch to computeSection; the tests parametrized over `section_kind` then cover them too.
"""

from CurvedSectionsLib.Logic import CurvedSectionsLogic, RuledSectionParameters

SECTION_KINDS = ("ruled",)


def computeSection(kind, scene, volumeNode, curveNodes, stepMm=1.0, halfWidthMm=20.0, interpolation="linear",
                   rotationDeg=0.0, outputs=None):
    """One section of volumeNode along curveNodes (a list; a ruled section uses the first)."""
    logic = CurvedSectionsLogic(scene)
    if kind == "ruled":
        parameters = RuledSectionParameters(rotationDeg=rotationDeg, halfWidthMm=halfWidthMm, stepMm=stepMm,
                                            interpolation=interpolation)
        return logic.computeRuledSection(volumeNode, curveNodes[0], parameters, outputs)
    raise ValueError(f"unknown section kind {kind!r}")


def cliArguments(kind, curvePaths, stepMm=1.0, halfWidthMm=20.0, interpolation="linear"):
    """The command line (after the program name) that computes the same section from files."""
    if kind == "ruled":
        return ["ruled", "--curve", str(curvePaths[0]), "--step", str(stepMm), "--half-width", str(halfWidthMm),
                "--interpolation", interpolation]
    raise ValueError(f"unknown section kind {kind!r}")
