"""User-driven flattening of free-form (Coons) surfaces (paper section 4), one module a step:

- ReferenceCurve: steps 1 to 3, the reference curve C_u0, the planes' normal and C'_u0 in the plane;
- Lines: step 4, the plane of each image column and where its line crosses C_u0 and C'_u0;
- CutSearch, PlaneCuts, FoldedCuts: step 5, the cuts of the columns' planes with the iso-curves;
- CutPoints: steps 5 and 6, the cut points and their distances along the lines;
- Raster: step 7, the 3D point of every pixel;
- Flatten: the public entry (flattenSurface, FlattenedSurface, distanceToReferenceMm, gridOverlay).
Compiled holds the compiled-or-numpy switch (USE_COMPILED), Blocks the blocks and threads the steps share.
Import from the modules themselves (Flatten for the public names): this file imports none of them, so that
Slicer's Reload, which reloads each module, leaves no stale name here.
"""
