"""The Slicer module's user interface: what needs the Slicer application (qt, ctk, slicer.app,
slicer.mrmlScene, the parameter node wrapper, ScriptedLoadableModule).

Parameters   the module's parameter node (parameterNodeWrapper) and its choices
ModuleLogic  the module logic (ScriptedLoadableModuleLogic) handing the parameter node to the library,
             and the layout registration
Widget       the module panel: qt wiring, timers, the parameter node; its parts are mixins:
  CurveList         the free-form curve list, the place widget, New curve
  Computing         auto-update and computing (progress dialog, Cancel, messages)
  FlattenedView     the layout, view F's layers, the link between F and the patient views
  MeasurementPanel  measuring markups placed on view F
  SegmentationCurvePanel  Curve from segmentation (the library's centerline, or SlicerVMTK's), Undo
  CrossSectionsPanel  cross-sections (straightened volume, table, lumen profile plot) and the rotational series
Busy         the busy indication (wait cursor, progress dialog from 0.5 s)
SelfTest     the Slicer self-test (ScriptedLoadableModuleTest) on the library's phantom; its cases of the
             Cross-sections and Curve from segmentation sections in SelfTestCrossSections, SelfTestSegmentationCurves

The module file CurvedSections.py puts CurvedSectionsWidget, CurvedSectionsLogic and CurvedSectionsTest in
its namespace, where Slicer looks them up, and reloads these modules (in the order above, after the
library) on Reload. What can run without Slicer is in CurvedSectionsLib, never here.
"""
