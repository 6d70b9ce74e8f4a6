"""A batch's output folder: its case folders (complete, replaced as a whole, never over an input), the staging
folders of cases being written, summary.csv, and what each case was computed from (for --resume)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil

from CurvedSectionsLib.cli import Run
from CurvedSectionsLib.Errors import CurvedSectionsError

SUMMARY_FILE = "summary.csv"
STAGING_PREFIX = ".curved-sections-case-"  # hidden staging folders in DIR, renamed to DIR/<case> when complete


def caseInputs(case) -> list[str]:
    """The files (and DICOM folders) a prepared case reads."""
    return [] if case.arguments is None else Run.inputPaths(argparse.Namespace(**case.arguments))


def refuseInputsAmongOutputs(outDir: str, inputPaths: list[str]) -> None:
    """The batch replaces summary.csv: it must be no input (the manifest, the config, a case's file)."""
    summaryPath = os.path.join(outDir, SUMMARY_FILE)
    if not os.path.exists(summaryPath):
        return
    for path in dict.fromkeys(inputPaths):
        if os.path.exists(path) and os.path.samefile(path, summaryPath):
            raise CurvedSectionsError(f"the input {path} is {summaryPath}, which the batch writes; inputs are never "
                                      "replaced: choose another output folder")


def foldersHoldingInputs(inputPaths: list[str]) -> dict:
    """{real path of a folder: an input it holds, at any depth} (the input itself included, for folders)."""
    folders = {}
    for path in dict.fromkeys(inputPaths):
        folder = os.path.realpath(path)
        while folder not in folders:
            folders[folder] = path
            parent = os.path.dirname(folder)
            if parent == folder:
                break
            folder = parent
    return folders


def inputInCaseFolder(caseFolder: str, foldersHoldingInputs: dict) -> str | None:
    """An input inside an existing case folder (which the case would replace as a whole), if any."""
    return foldersHoldingInputs.get(os.path.realpath(caseFolder))


def changesSinceComputed(case, folder: str) -> list[str]:
    """What changed since the case in folder was computed (report.json's computedFrom): option names, input files;
    everything ("its inputs and options") where the report does not say what it was computed from."""
    try:
        with open(os.path.join(folder, "report.json"), encoding="utf-8") as file:
            recorded = json.load(file).get("computedFrom")
    except (OSError, ValueError, AttributeError):
        recorded = None
    current = Run.computedFrom(case.command, argparse.Namespace(**case.arguments))
    if not isinstance(recorded, dict):
        return ["its inputs and options (not recorded)"]
    if recorded.get("command") != current["command"]:
        return [f"type {recorded.get('command')} -> {current['command']}"]
    before = recorded.get("options") if isinstance(recorded.get("options"), dict) else {}
    changes = [key for key in sorted(set(before) | set(current["options"]))
               if before.get(key) != current["options"].get(key)]
    files = recorded.get("files") if isinstance(recorded.get("files"), dict) else {}
    changes += [os.path.basename(path) for path in sorted(set(files) | set(current["files"]))
                if files.get(path) != current["files"].get(path)]
    return changes


def caseIsComplete(folder: str, fileNames) -> bool:
    """A case folder holds a readable report.json and every file the case writes."""
    try:
        with open(os.path.join(folder, "report.json"), encoding="utf-8") as file:
            json.load(file)
    except (OSError, ValueError):
        return False
    return all(os.path.isfile(os.path.join(folder, name)) for name in fileNames)


def moveInPlace(stagingFolder: str, caseFolder: str, overwrite: bool) -> None:
    """Renames the complete staging folder to the case folder (replacing it only with overwrite)."""
    if os.path.exists(caseFolder):
        if not overwrite:
            raise CurvedSectionsError(f"{caseFolder} already exists; use --overwrite to replace it")
        oldFolder = stagingFolder + "-old"
        os.rename(caseFolder, oldFolder)
        os.rename(stagingFolder, caseFolder)
        shutil.rmtree(oldFolder, ignore_errors=True)
    else:
        os.rename(stagingFolder, caseFolder)


def removeStagingFolders(outDir: str) -> None:
    """What an interrupted run left: never under a final name."""
    for name in os.listdir(outDir):
        if name.startswith(STAGING_PREFIX) or (name.startswith(f".{SUMMARY_FILE}.")):
            logging.info("removing %s, left by an interrupted run", name)
            path = os.path.join(outDir, name)
            shutil.rmtree(path, ignore_errors=True) if os.path.isdir(path) else os.remove(path)


def caseFolderProblem(caseFolder: str, foldersHoldingInputs: dict) -> str | None:
    """Why an existing case folder can never be replaced: it is a file, or it holds an input."""
    if os.path.lexists(caseFolder) and not os.path.isdir(caseFolder):
        return f"{caseFolder} is a file, not a case folder; it is never replaced: rename the case"
    inputPath = inputInCaseFolder(caseFolder, foldersHoldingInputs) if os.path.exists(caseFolder) else None
    if inputPath is not None:
        return (f"{caseFolder} holds the input {inputPath}; a case folder is replaced as a whole and inputs never "
                "are: move the input or rename the case")
    return None
