"""The project's documented errors."""


class CurvedSectionsError(ValueError):
    """Bad input or a request that cannot be fulfilled; the message names the problem.

    It derives from ValueError so that callers that catch ValueError keep working.
    """


class SectionCancelled(Exception):
    """A computation stopped by its progress callback (for example the Cancel button of a progress dialog).

    The logic raises nothing itself: a progress callback given to SectionLogic.computeRuledSection or
    computeFreeformSection raises it between two stages, and the computation stops there, before any node
    of the scene was created or changed. It is not a CurvedSectionsError: nothing is wrong with the input,
    and callers that report bad input (the command line, batches, the widget's error message) must not
    report a cancel as one.
    """
