#-----------------------------------------------------------------------------
set(MODULE_NAME CurvedSections)

#-----------------------------------------------------------------------------
# Every Python file of the module, of its library package and of its user interface package, listed
# explicitly (Testing/test_SlicerModuleFiles.py checks that each file of both packages is listed).
# CurvedSectionsGui/ needs the Slicer application (qt, slicer.app). CurvedSectionsWeb/, the browser front
# end, is not listed: it runs on trame outside Slicer, is installed by pip (the web extra), and the module
# never imports it.
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ${MODULE_NAME}Lib/__init__.py
  ${MODULE_NAME}Lib/AutoUpdate.py
  ${MODULE_NAME}Lib/CrossSectionLogic.py
  ${MODULE_NAME}Lib/Errors.py
  ${MODULE_NAME}Lib/Logic.py
  ${MODULE_NAME}Lib/OutputNodes.py
  ${MODULE_NAME}Lib/Phantom.py
  ${MODULE_NAME}Lib/Request.py
  ${MODULE_NAME}Lib/SectionResults.py
  ${MODULE_NAME}Lib/Warmup.py
  ${MODULE_NAME}Lib/cli/__init__.py
  ${MODULE_NAME}Lib/cli/Batch.py
  ${MODULE_NAME}Lib/cli/CaseFolders.py
  ${MODULE_NAME}Lib/cli/CenterlineCommand.py
  ${MODULE_NAME}Lib/cli/Cli.py
  ${MODULE_NAME}Lib/cli/CrossSectionsCommand.py
  ${MODULE_NAME}Lib/cli/CrossSectionsOptions.py
  ${MODULE_NAME}Lib/cli/Demo.py
  ${MODULE_NAME}Lib/cli/Options.py
  ${MODULE_NAME}Lib/cli/Run.py
  ${MODULE_NAME}Lib/compute/__init__.py
  ${MODULE_NAME}Lib/compute/Backend.py
  ${MODULE_NAME}Lib/compute/DistortionKernels.py
  ${MODULE_NAME}Lib/compute/FlatteningKernels.py
  ${MODULE_NAME}Lib/compute/SamplingKernels.py
  ${MODULE_NAME}Lib/compute/SurfaceKernels.py
  ${MODULE_NAME}Lib/compute/Threads.py
  ${MODULE_NAME}Lib/files/__init__.py
  ${MODULE_NAME}Lib/files/CrossSectionOutputs.py
  ${MODULE_NAME}Lib/files/FileIO.py
  ${MODULE_NAME}Lib/files/Inputs.py
  ${MODULE_NAME}Lib/files/Outputs.py
  ${MODULE_NAME}Lib/files/ProfilePlot.py
  ${MODULE_NAME}Lib/files/SceneBundle.py
  ${MODULE_NAME}Lib/geometry/__init__.py
  ${MODULE_NAME}Lib/geometry/CoonsCurves.py
  ${MODULE_NAME}Lib/geometry/CoonsMesh.py
  ${MODULE_NAME}Lib/geometry/CoonsSurface.py
  ${MODULE_NAME}Lib/geometry/CrossSections.py
  ${MODULE_NAME}Lib/geometry/Curves.py
  ${MODULE_NAME}Lib/geometry/Distortion.py
  ${MODULE_NAME}Lib/geometry/IsoCurves.py
  ${MODULE_NAME}Lib/geometry/Lumen.py
  ${MODULE_NAME}Lib/geometry/Mapping.py
  ${MODULE_NAME}Lib/geometry/RuledSurface.py
  ${MODULE_NAME}Lib/geometry/flattening/__init__.py
  ${MODULE_NAME}Lib/geometry/flattening/Blocks.py
  ${MODULE_NAME}Lib/geometry/flattening/Compiled.py
  ${MODULE_NAME}Lib/geometry/flattening/Coverage.py
  ${MODULE_NAME}Lib/geometry/flattening/CutPoints.py
  ${MODULE_NAME}Lib/geometry/flattening/CutSearch.py
  ${MODULE_NAME}Lib/geometry/flattening/Flatten.py
  ${MODULE_NAME}Lib/geometry/flattening/FoldedCuts.py
  ${MODULE_NAME}Lib/geometry/flattening/Lines.py
  ${MODULE_NAME}Lib/geometry/flattening/Orientation.py
  ${MODULE_NAME}Lib/geometry/flattening/PlaneCuts.py
  ${MODULE_NAME}Lib/geometry/flattening/Raster.py
  ${MODULE_NAME}Lib/geometry/flattening/ReferenceCurve.py
  ${MODULE_NAME}Lib/mrml/__init__.py
  ${MODULE_NAME}Lib/mrml/Measurement.py
  ${MODULE_NAME}Lib/mrml/MrmlAdapters.py
  ${MODULE_NAME}Lib/mrml/VoxelTypes.py
  ${MODULE_NAME}Lib/sampling/__init__.py
  ${MODULE_NAME}Lib/sampling/CompiledPlan.py
  ${MODULE_NAME}Lib/sampling/Interpolation.py
  ${MODULE_NAME}Lib/sampling/PointSampling.py
  ${MODULE_NAME}Lib/sampling/RuledGridSampling.py
  ${MODULE_NAME}Lib/sampling/Sampling.py
  ${MODULE_NAME}Lib/sampling/VtkCubic.py
  ${MODULE_NAME}Lib/segmentation/__init__.py
  ${MODULE_NAME}Lib/segmentation/Centerline.py
  ${MODULE_NAME}Lib/segmentation/CenterlineCurves.py
  ${MODULE_NAME}Lib/segmentation/Masks.py
  ${MODULE_NAME}Lib/segmentation/SegmentationCurves.py
  ${MODULE_NAME}Lib/views/__init__.py
  ${MODULE_NAME}Lib/views/CrossSectionViews.py
  ${MODULE_NAME}Lib/views/FlattenedViewLink.py
  ${MODULE_NAME}Lib/views/SectionInputs.py
  ${MODULE_NAME}Lib/views/WidgetSupport.py
  ${MODULE_NAME}Gui/__init__.py
  ${MODULE_NAME}Gui/Parameters.py
  ${MODULE_NAME}Gui/ModuleLogic.py
  ${MODULE_NAME}Gui/CurveList.py
  ${MODULE_NAME}Gui/Busy.py
  ${MODULE_NAME}Gui/Computing.py
  ${MODULE_NAME}Gui/FlattenedView.py
  ${MODULE_NAME}Gui/MeasurementPanel.py
  ${MODULE_NAME}Gui/CrossSectionsPanel.py
  ${MODULE_NAME}Gui/SegmentationCurvePanel.py
  ${MODULE_NAME}Gui/Widget.py
  ${MODULE_NAME}Gui/SelfTestCrossSections.py
  ${MODULE_NAME}Gui/SelfTestSegmentationCurves.py
  ${MODULE_NAME}Gui/SelfTest.py
  )

set(MODULE_PYTHON_RESOURCES
  Resources/Icons/${MODULE_NAME}.png
  Resources/UI/${MODULE_NAME}.ui
  )

#-----------------------------------------------------------------------------
slicerMacroBuildScriptedModule(
  NAME ${MODULE_NAME}
  SCRIPTS ${MODULE_PYTHON_SCRIPTS}
  RESOURCES ${MODULE_PYTHON_RESOURCES}
  WITH_GENERIC_TESTS
  )

#-----------------------------------------------------------------------------
if(BUILD_TESTING)
  # Register the ScriptedLoadableModuleTest subclass the module file imports (CurvedSectionsTest, from
  # CurvedSectionsGui/SelfTest.py) as a ctest: it drives the widget on the library's phantom, without network access.
  # The test is also available at runtime (Reload and Test in developer mode).
  slicer_add_python_unittest(SCRIPT ${MODULE_NAME}.py)
endif()
