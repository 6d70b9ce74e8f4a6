"""The kinds of section that kind-independent tests run over, behind one call.

A ruled section runs along the first given curve. A free-form (Coons) section runs through boundary
curves: given two or more, those; given one, that curve between two derived from it (boundaryCurves):
its copies moved halfWidthMm to either side along the ruling of the curve's PCA frame (a ruled section's
ruling, rotated by rotationDeg like it), and spread FREEFORM_SPREAD apart across the ruling, so that the
surface is a saddle, not developable, and its flattening keeps distances along its lines and its
reference curve only. Both kinds then cover about the same part of the volume around the curve.

Tests that count nodes or reuse a section's curves take them from boundaryCurves once; computeSection
given one curve adds the two derived ones to the scene each time.
"""

import numpy as np
from vtk.util import numpy_support

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.Logic import SectionLogic, FreeformSectionParameters, RuledSectionParameters
from CurvedSectionsLib.mrml.MrmlAdapters import addCurve, createScene
from CurvedSectionsLib.geometry.RuledSurface import pcaFrame, rulingVector

SECTION_KINDS = ("ruled", "freeform")
FREEFORM_SPREAD = 0.1  # the derived curves are 10 % wider than the given one, across the ruling
SUPERIOR_RAS = np.array([0.0, 0.0, 1.0])


def boundaryCurves(kind, scene, curveNodes, halfWidthMm=20.0, rotationDeg=0.0, spread=FREEFORM_SPREAD):
    """The curve nodes a section of this kind through curveNodes is computed on (see the module notes).

    The derived curves go through the given curve's control points moved so, with its curve type (markups
    files do not keep it: a curve read back is a spline, the default), in its local coordinates and under its
    parent transform, so that they move with it. With spread 0 they are the curve translated by -+halfWidthMm
    along the ruling: the surface is then the ruled one, flattened alike.
    """
    if kind == "ruled":
        return list(curveNodes[:1])
    if kind != "freeform":
        raise ValueError(f"unknown section kind {kind!r}")
    if len(curveNodes) > 1:
        return list(curveNodes)
    curve = curveNodes[0]
    controlPoints = np.array([curve.GetNthControlPointPosition(index)
                              for index in range(curve.GetNumberOfControlPoints())]).reshape(-1, 3)
    interpolated = curve.GetCurvePoints()  # as Slicer draws the curve, in its local coordinates
    points = (numpy_support.vtk_to_numpy(interpolated.GetData()).astype(float)
              if interpolated is not None and interpolated.GetNumberOfPoints() > 1 else controlPoints)
    distinct = len(points) > 1 and np.ptp(points, axis=0).max() > 0  # else the section refuses the copies
    ruling = rulingVector(pcaFrame(points), rotationDeg) if distinct else SUPERIOR_RAS
    centre = points.mean(axis=0) if len(points) else np.zeros(3)
    across = (controlPoints - centre) - np.outer((controlPoints - centre) @ ruling, ruling)
    derived = []
    for side, name in ((-1.0, "below"), (1.0, "above")):
        node = addCurve(scene, controlPoints + side * halfWidthMm * ruling + spread * across,
                        f"{curve.GetName()} {name}", curve.GetClassName())
        node.SetCurveType(curve.GetCurveType())
        node.SetAndObserveTransformNodeID(curve.GetTransformNodeID())
        derived.append(node)
    return [derived[0], curve, derived[1]]


def computeSection(kind, scene, volumeNode, curveNodes, stepMm=1.0, halfWidthMm=20.0, interpolation="linear",
                   rotationDeg=0.0, outputs=None, **freeformParameters):
    """One section of volumeNode along curveNodes (a list; see the module notes).

    freeformParameters are further fields of FreeformSectionParameters (referenceU, planeNormal_RAS, ...).
    """
    logic = SectionLogic(scene)
    if kind == "ruled":
        if freeformParameters:
            raise TypeError(f"not parameters of a ruled section: {', '.join(freeformParameters)}")
        parameters = RuledSectionParameters(rotationDeg=rotationDeg, halfWidthMm=halfWidthMm, stepMm=stepMm,
                                            interpolation=interpolation)
        return logic.computeRuledSection(volumeNode, curveNodes[0], parameters, outputs)
    if kind == "freeform":
        curves = boundaryCurves(kind, scene, curveNodes, halfWidthMm, rotationDeg)
        parameters = FreeformSectionParameters(stepMm=stepMm, interpolation=interpolation, **freeformParameters)
        return logic.computeFreeformSection(volumeNode, curves, parameters, outputs)
    raise ValueError(f"unknown section kind {kind!r}")


def cliArguments(kind, curvePaths, stepMm=1.0, halfWidthMm=20.0, interpolation="linear"):
    """The command line (after the program name) that computes the same section from files.

    A free-form section of one curve file also writes its two derived curves (boundaryCurves) beside
    it, as <name>.below.mrk.json and <name>.above.mrk.json in LPS.
    """
    if kind == "ruled":
        return ["ruled", "--curve", str(curvePaths[0]), "--step", str(stepMm), "--half-width", str(halfWidthMm),
                "--interpolation", interpolation]
    if kind == "freeform":
        paths = [str(path) for path in curvePaths]
        if len(paths) == 1:
            scene = createScene()
            below, _, above = boundaryCurves(kind, scene, [FileIO.readCurve(scene, paths[0])], halfWidthMm)
            stem = paths[0][:-len(".mrk.json")] if paths[0].endswith(".mrk.json") else paths[0]
            paths = [f"{stem}.below.mrk.json", paths[0], f"{stem}.above.mrk.json"]
            FileIO.writeCurve(paths[0], below)
            FileIO.writeCurve(paths[2], above)
        return ["freeform", *[argument for path in paths for argument in ("--curve", path)], "--step", str(stepMm),
                "--interpolation", interpolation]
    raise ValueError(f"unknown section kind {kind!r}")


def onSurface(result):
    """(rows, columns): True where a flattened pixel has a surface point (its mapping is finite)."""
    return result.grid.onSurface if result.sectionType == "ruled" else result.flattening.covered


def alongCurveAxis(kind):
    """The image axis (numpy: 0 rows, 1 columns) that runs along the curve: ruled sections unroll it
    into the columns; free-form ones turn their lines, which run along the boundary curves, into columns
    whose pixels run along axis 0."""
    return {"ruled": 1, "freeform": 0}[kind]


def assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve(flattening, toleranceMm):
    """The free-form flattening's invariants (flattening.Flatten module notes): image column c is the line of its own
    plane, through the point of C_u0 at x = lineX[c] along C'_u0 (lineX every step from column 0, whose plane
    passes through M_0); its transversal curve lies in that plane and becomes the straight line x = lineX[c]
    keeping the distances between its cut points; C'_u0 keeps the chords between the M_j; in the image,
    column 0 is the line C'_h,0 (each pixel the point at its distance along C_h,0), and no two pixels next to
    each other along a column are further apart on the surface than the step (they are the step apart along
    the lines). Distances across the lines are not kept on a surface that is not developable: nothing is
    asserted about them."""
    cuts, lineY, reference, lines = flattening.cut_RAS, flattening.lineY, flattening.reference, flattening.lines
    valid = np.all(np.isfinite(cuts), axis=-1)
    assert np.array_equal(valid, np.isfinite(lineY))
    heights = np.einsum("jax,x->ja", cuts - lines.points_RAS[:, None], flattening.planeNormal_RAS)
    assert np.abs(heights[valid]).max() <= toleranceMm
    np.testing.assert_array_equal(cuts[:, flattening.referenceColumn], lines.points_RAS)
    np.testing.assert_array_equal(lines.points_RAS[0], reference.points_RAS[0])
    np.testing.assert_allclose(lineY[:, flattening.referenceColumn], lines.points2D[:, 1], atol=toleranceMm)
    np.testing.assert_allclose(lines.points2D[:, 1], np.interp(lines.points2D[:, 0], flattening.reference2D[:, 0],
                                                               flattening.reference2D[:, 1]), atol=toleranceMm)
    np.testing.assert_array_equal(flattening.lineX, lines.points2D[:, 0])
    np.testing.assert_allclose(flattening.lineX, flattening.originXMm + np.arange(flattening.shape[1])
                               * flattening.stepMm, atol=1e-9)
    assert np.all(np.diff(flattening.lineX) > 0)
    both = valid[:, 1:] & valid[:, :-1]
    segments3D = np.linalg.norm(np.diff(cuts, axis=1), axis=-1)
    np.testing.assert_allclose(np.abs(np.diff(lineY, axis=1))[both], segments3D[both], atol=toleranceMm)
    chords3D = np.linalg.norm(np.diff(reference.points_RAS, axis=0), axis=-1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(flattening.reference2D, axis=0), axis=-1), chords3D,
                               atol=toleranceMm)

    step, mapping, covered = flattening.stepMm, flattening.mapping_RAS, flattening.covered
    ys = flattening.originYMm + np.arange(flattening.shape[0]) * step
    line = valid[0]
    order = np.argsort(lineY[0, line])
    onLine = np.column_stack([np.interp(ys[covered[:, 0]], lineY[0, line][order], cuts[0, line][order][:, axis])
                              for axis in range(3)])
    np.testing.assert_allclose(mapping[covered[:, 0], 0], onLine, atol=toleranceMm)
    neighbours = covered[1:] & covered[:-1]
    assert np.all(np.linalg.norm(np.diff(mapping, axis=0), axis=-1)[neighbours] <= step + toleranceMm)


def assertSectionInvariants(result, volumeNode):
    """What holds for any section of either kind: the mapping is finite exactly on the surface (ruled: the grid's
    onSurface, free-form: where a quad of the flattening covers the pixel), the inside mask lies within it and
    the image holds the volume's fill value outside the mask; and its flattening's own invariant: ruled,
    neighbouring rows are the step apart along the ruling; free-form, see
    assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve."""
    from CurvedSectionsLib.mrml.MrmlAdapters import fillValue

    finite = np.isfinite(result.mapping_RAS)
    on = onSurface(result)
    assert np.array_equal(finite.all(axis=-1), finite.any(axis=-1)) and np.array_equal(finite.all(axis=-1), on)
    assert not (result.insideMask & ~on).any()
    assert np.all(result.image[~result.insideMask] == np.asarray(fillValue(volumeNode), dtype=result.image.dtype))
    scale = max(1.0, float(np.nanmax(np.abs(result.mapping_RAS)))) if on.any() else 1.0
    toleranceMm = 1e-9 * scale
    if result.sectionType == "ruled":
        grid = result.grid
        both = grid.onSurface[1:] & grid.onSurface[:-1]
        steps = np.diff(result.mapping_RAS, axis=0)[both]
        np.testing.assert_allclose(steps, np.broadcast_to(grid.stepMm * grid.ruling_RAS, steps.shape), atol=toleranceMm)
    else:
        assertDistancesAreKeptAlongTheLinesAndTheReferenceCurve(result.flattening, toleranceMm)
