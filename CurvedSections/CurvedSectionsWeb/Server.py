"""`curved-sections web`: loads a volume (or builds the phantom), starts the trame server, prints its address.

Besides the page, the server answers GET /curved-sections/status with a JSON summary of its scene:
curves, section, output node sizes, views (what the browser tests check).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys

from CurvedSectionsLib.Errors import CurvedSectionsError

STATUS_PATH = "/curved-sections/status"
PHANTOM_SPACING_MM = 2.0


def volumeLoader(volumePath: str | None, phantomSpacingMm: float = PHANTOM_SPACING_MM):
    """loadVolume(scene) for the app: the file as the command line reads it, or the phantom."""

    def loadVolume(scene):
        if volumePath:
            from CurvedSectionsLib.files import FileIO

            return FileIO.readVolume(scene, volumePath)
        from CurvedSectionsLib.mrml.MrmlAdapters import addVolumeFromArray
        from CurvedSectionsLib.Phantom import makePhantom

        phantom = makePhantom(spacingMm=phantomSpacingMm)
        return addVolumeFromArray(scene, phantom.array_KJI, phantom.ijkToRas, "Phantom")

    return loadVolume


@contextlib.contextmanager
def _argumentsHiddenFromTrame():
    """trame's server reads sys.argv itself (its own --port, --host, --timeout ...): it gets none of ours."""
    saved = sys.argv
    sys.argv = saved[:1]
    try:
        yield
    finally:
        sys.argv = saved


def _quietVtk() -> None:
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()
    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)


def runServer(volumePath: str | None = None, port: int = 8080, host: str = "127.0.0.1", openBrowser: bool = False,
              quiet: bool = True) -> None:
    """Builds the app and serves it until interrupted; prints 'CurvedSections web: http://HOST:PORT/' once
    it listens (port 0 picks a free port)."""
    if volumePath and not os.path.isfile(volumePath):  # said before seconds of setting up the views
        raise CurvedSectionsError(f"volume file not found: {volumePath}")
    from CurvedSectionsWeb.App import CurvedSectionsWebApp

    if quiet:
        _quietVtk()
    from CurvedSectionsLib.Warmup import warmUpInBackground

    warmUpInBackground()  # the kernels compile (or load from their cache) in a thread; numpy serves meanwhile
    app = CurvedSectionsWebApp(volumeLoader(volumePath))
    server = app.server

    def announce(**_):
        sys.stdout.write(f"CurvedSections web: http://{host}:{server.port}/ (status: {STATUS_PATH})\n")
        sys.stdout.flush()

    server.controller.on_server_ready.add(announce)
    logging.info("CurvedSections web: volume %s, serving on %s:%s", app.volumeNode.GetName(), host, port)
    with _argumentsHiddenFromTrame():
        server.start(port=port, host=host, open_browser=openBrowser, show_connection_info=False, timeout=0)
