cmake_minimum_required(VERSION 3.20.6...3.22.6 FATAL_ERROR)

project(CurvedSections)

#-----------------------------------------------------------------------------
# Extension meta-information (the category is in the Extensions Index entry, CurvedSections.json)
set(EXTENSION_HOMEPAGE "https://github.com/curved-sections/SlicerCurvedSections")
set(EXTENSION_CONTRIBUTORS "CurvedSections developers")
set(EXTENSION_DESCRIPTION "Curved cross-sections of volume images, flattened: a ruled surface along one markups curve (the aorta, the dental arch for a panoramic view) or a free-form surface through several curves (a vessel and its branches) cuts the volume, is shown textured in 3D and unrolled into a 2D image on which distances are measured in true millimetres and every pixel maps back to its 3D point. After Saroul, Gerlach and Hersch, Exploring curved anatomic structures with surface sections, IEEE Visualization 2003.")
set(EXTENSION_ICONURL "https://github.com/curved-sections/SlicerCurvedSections/raw/main/Resources/Icons/CurvedSections.png")
set(EXTENSION_SCREENSHOTURLS "https://github.com/curved-sections/SlicerCurvedSections/raw/main/Screenshots/1.png https://github.com/curved-sections/SlicerCurvedSections/raw/main/Screenshots/aorta-ruled-mip.png https://github.com/curved-sections/SlicerCurvedSections/raw/main/Screenshots/aorta-tree-freeform.png https://github.com/curved-sections/SlicerCurvedSections/raw/main/Screenshots/aorta-cross-sections.png")
set(EXTENSION_DEPENDS "NA") # Specified as a list or "NA" if no dependencies

#-----------------------------------------------------------------------------
# Extension dependencies
find_package(Slicer REQUIRED)
include(${Slicer_USE_FILE})

#-----------------------------------------------------------------------------
# Extension modules
add_subdirectory(CurvedSections)
## NEXT_MODULE

#-----------------------------------------------------------------------------
include(${Slicer_EXTENSION_GENERATE_CONFIG})
include(${Slicer_EXTENSION_CPACK})
