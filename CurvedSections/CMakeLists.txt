#-----------------------------------------------------------------------------
set(MODULE_NAME CurvedSections)

#-----------------------------------------------------------------------------
# Every Python file of the module, of its library package and of its user interface package, listed
# explicitly (Testing/test_SlicerModuleFiles.py checks that each file of both packages is listed).
# CurvedSectionsLib/web/, the browser front end, ships as files only: it runs on trame outside Slicer and
# the module never imports it. CurvedSectionsGui/ needs the Slicer application (qt, slicer.app).
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ${MODULE_NAME}Lib/__init__.py
  ${MODULE_NAME}Lib/Errors.py
  ${MODULE_NAME}Lib/Curves.py
  ${MODULE_NAME}Lib/Mapping.py
  ${MODULE_NAME}Lib/CompiledSamplingKernels.py
  ${MODULE_NAME}Lib/CompiledFlatteningKernels.py
  ${MODULE_NAME}Lib/CompiledDistortionKernels.py
  ${MODULE_NAME}Lib/CompiledSurfaceKernels.py
  ${MODULE_NAME}Lib/CompiledSampling.py
  ${MODULE_NAME}Lib/Sampling.py
  ${MODULE_NAME}Lib/RuledSurface.py
  ${MODULE_NAME}Lib/CoonsSurface.py
  ${MODULE_NAME}Lib/Flattening.py
  ${MODULE_NAME}Lib/Distortion.py
  ${MODULE_NAME}Lib/Phantom.py
  ${MODULE_NAME}Lib/MrmlAdapters.py
  ${MODULE_NAME}Lib/FileIO.py
  ${MODULE_NAME}Lib/Inputs.py
  ${MODULE_NAME}Lib/Logic.py
  ${MODULE_NAME}Lib/Measurement.py
  ${MODULE_NAME}Lib/Outputs.py
  ${MODULE_NAME}Lib/SceneBundle.py
  ${MODULE_NAME}Lib/Cli.py
  ${MODULE_NAME}Lib/Batch.py
  ${MODULE_NAME}Lib/Demo.py
  ${MODULE_NAME}Lib/WidgetSupport.py
  ${MODULE_NAME}Lib/web/__init__.py
  ${MODULE_NAME}Lib/web/Controller.py
  ${MODULE_NAME}Lib/web/Page.py
  ${MODULE_NAME}Lib/web/App.py
  ${MODULE_NAME}Lib/web/Server.py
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
