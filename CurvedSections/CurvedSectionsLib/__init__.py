"""CurvedSections library: curved cross-sections of volume images, headless.

Pure numpy/scipy geometry lives in modules that know nothing of MRML (Curves, RuledSurface,
Sampling, Phantom); MrmlAdapters and Logic take a scene or nodes as arguments; Cli is the
command line. Nothing here needs the Slicer application.
"""

__version__ = "0.1.0"
