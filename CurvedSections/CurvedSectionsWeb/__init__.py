"""CurvedSections in the browser, on trame-slicer: Slicer's own slice, 3D and markups views served to a page.

Only user-interface code lives here; every section is computed by the same SectionLogic and
Measurement calls the Slicer module uses. The trame dependencies are the optional extra `web`
(`pip install .[web]`, or `make web`), so nothing outside this package imports trame, and the Slicer
extension never imports this package.

  Controller   curves, parameters and live recomputation on MRML nodes (no trame: unit-testable)
  Curves       the controller's curve list: add, select, reorder, delete and undo, placing points
  Saving       the outputs zip of the page's Save, curve files named after the curves
  Probe        values under the mouse: the volume's value and unit, a flattened pixel's 3D point (MRML only)
  WindowLevel  one window/level for the slice views, flattened images and 3D texture; presets, auto, slider
  Overlays     orientation letters, slice positions, rulers, the probe's state for the page
  Upload       volumes, zipped DICOM and segmentations read from uploaded files (MRML only); UploadControls the
               page's upload buttons and the volume swap
  Tabs         one controlling tab; the others read-only until they take control
  Page         the page: views layout and side panel (trame, vuetify)
  App          the trame application: Slicer views, state bindings, flattened-view clicks, downloads
  Server       `curved-sections web`: loads the volume, starts the server, serves the status JSON
"""

# The extra the package needs; Cli.py names it in its message when it is missing.
WEB_EXTRA_REQUIREMENT = "trame-slicer[standalone]==2.0.0"
