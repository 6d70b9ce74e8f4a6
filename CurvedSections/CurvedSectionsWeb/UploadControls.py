"""The page's upload buttons (trame-slicer's LoadVolumeButton: files sent in chunks) and what the app does with
what arrives: a new volume replaces the one shown (the curves stay; the section is recomputed on it), a
segmentation is shown over the patient slice views (their foreground layer, in the label colours).
"""

from __future__ import annotations

import logging
import tempfile

from trame_server.utils.typed_state import TypedState
from trame_slicer.app.ui.load_volume_ui import LoadVolumeButton, LoadVolumeItemsState
from trame_slicer.utils import write_client_files_to_dir

from CurvedSectionsLib.Errors import CurvedSectionsError
from CurvedSectionsWeb import Probe, Upload
from CurvedSectionsWeb.Controller import SUCCESS, WARNING, Message

SEGMENTATION_OPACITY = 0.6


class UploadControls:
    def __init__(self, app):
        self.app = app
        self.segmentationNode = None

    def buildUi(self) -> None:
        from trame.widgets import html

        with html.Div(classes="d-flex align-center ga-1 text-caption"):
            for elementId, title, icon, handler in (
                    ("cs-upload-volume", "Open a volume (NRRD, NIfTI, MHA or a zipped DICOM folder)", "mdi-file-upload",
                     self.onVolumeFiles),
                    ("cs-upload-segmentation", "Open a segmentation (label map or .seg.nrrd)", "mdi-layers-plus",
                     self.onSegmentationFiles)):
                typedState = TypedState(self.app.state, LoadVolumeItemsState, namespace=elementId.replace("-", "_"))
                button = LoadVolumeButton(name=title, load_directory=False, icon=icon, typed_state=typedState,
                                          id=elementId)
                button.on_load_volume.connect(handler)
            html.Span("open a volume / a segmentation", classes="text-grey")

    def _written(self, files, read):
        with tempfile.TemporaryDirectory(prefix="curved-sections-upload-") as folder:
            return read(self.app.slicerApp.scene, write_client_files_to_dir(files, folder))

    def onVolumeFiles(self, files: list[dict]) -> None:
        self._reporting(lambda: self.replaceVolume(self._written(files, Upload.readVolumeUpload)))

    def onSegmentationFiles(self, files: list[dict]) -> None:
        self._reporting(lambda: self.showSegmentation(self._written(files, Upload.readSegmentationUpload)))

    def _reporting(self, action) -> None:
        try:
            action()
        except CurvedSectionsError as error:
            self.app.controller.message = Message(WARNING, str(error))
        except Exception as error:  # said in the page, not only in the log
            logging.exception("CurvedSections web: loading an upload failed")
            self.app.controller.message = Message(WARNING, f"cannot load the upload: {type(error).__name__}: {error}")
        self.app._onControllerUpdated(self.app.controller)

    def replaceVolume(self, volumeNode) -> None:
        app = self.app
        old = app.volumeNode
        app.volumeNode = volumeNode
        app.controller.volumeNode = volumeNode
        app.windowLevelLink.setVolume(volumeNode)
        unit = Probe.valueUnit(volumeNode)
        app.windowLevelControls.setVolume(unit)
        app.overlays.unit = unit
        for view in app.sliceViews.values():
            view.set_background_volume_id(volumeNode.GetID())
            view.fit_view_to_content()
        with app.state:
            app.state.cs_volumeName = volumeNode.GetName()
        if old is not None and old is not volumeNode:
            app.slicerApp.scene.RemoveNode(old)
        app.controller.message = Message(SUCCESS, f"volume {volumeNode.GetName()} loaded")
        app.controller.requestUpdate()

    def showSegmentation(self, labelmapNode) -> None:
        app = self.app
        if self.segmentationNode is not None and self.segmentationNode is not labelmapNode:
            app.slicerApp.scene.RemoveNode(self.segmentationNode)
        self.segmentationNode = labelmapNode
        # As the slice views' foreground, in the label map's colours (their label layer stays blank in the page)
        for view in app.sliceViews.values():
            view.set_foreground_volume_id(labelmapNode.GetID())
            view.set_foreground_opacity(SEGMENTATION_OPACITY)
        with app.state:
            app.state.cs_segmentationName = labelmapNode.GetName()
        app.controller.message = Message(SUCCESS, f"segmentation {labelmapNode.GetName()} shown on the slice views")
