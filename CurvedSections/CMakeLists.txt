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
  ${MODULE_NAME}Lib/Errors.py
  ${MODULE_NAME}Lib/Logic.py
  ${MODULE_NAME}Lib/Phantom.py
  ${MODULE_NAME}Lib/cli/__init__.py
  ${MODULE_NAME}Lib/cli/Batch.py
  ${MODULE_NAME}Lib/cli/CenterlineCommand.py
  ${MODULE_NAME}Lib/cli/Cli.py
  ${MODULE_NAME}Lib/cli/Demo.py
  ${MODULE_NAME}Lib/compute/__init__.py
  ${MODULE_NAME}Lib/compute/Backend.py
  ${MODULE_NAME}Lib/compute/DistortionKernels.py
  ${MODULE_NAME}Lib/compute/FlatteningKernels.py
  ${MODULE_NAME}Lib/compute/SamplingKernels.py
  ${MODULE_NAME}Lib/compute/SurfaceKernels.py
  ${MODULE_NAME}Lib/compute/Threads.py
  ${MODULE_NAME}Lib/files/__init__.py
  ${MODULE_NAME}Lib/files/FileIO.py
  ${MODULE_NAME}Lib/files/Inputs.py
  ${MODULE_NAME}Lib/files/Outputs.py
  ${MODULE_NAME}Lib/files/SceneBundle.py
  ${MODULE_NAME}Lib/geometry/__init__.py
  ${MODULE_NAME}Lib/geometry/CoonsSurface.py
  ${MODULE_NAME}Lib/geometry/Curves.py
  ${MODULE_NAME}Lib/geometry/Distortion.py
  ${MODULE_NAME}Lib/geometry/Flattening.py
  ${MODULE_NAME}Lib/geometry/Mapping.py
  ${MODULE_NAME}Lib/geometry/RuledSurface.py
  ${MODULE_NAME}Lib/mrml/__init__.py
  ${MODULE_NAME}Lib/mrml/Measurement.py
  ${MODULE_NAME}Lib/mrml/MrmlAdapters.py
  ${MODULE_NAME}Lib/sampling/__init__.py
  ${MODULE_NAME}Lib/sampling/Sampling.py
  ${MODULE_NAME}Lib/segmentation/__init__.py
  ${MODULE_NAME}Lib/segmentation/Centerline.py
  ${MODULE_NAME}Lib/segmentation/CenterlineCurves.py
  ${MODULE_NAME}Lib/segmentation/Masks.py
  ${MODULE_NAME}Lib/views/__init__.py
  ${MODULE_NAME}Lib/views/WidgetSupport.py
  ${MODULE_NAME}Gui/__init__.py
  ${MODULE_NAME}Gui/Parameters.py
  ${MODULE_NAME}Gui/ModuleLogic.py
  ${MODULE_NAME}Gui/Widget.py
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
