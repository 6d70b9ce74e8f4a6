"""The project's documented errors."""


class CurvedSectionsError(ValueError):
    """Bad input or a request that cannot be fulfilled; the message names the problem.

    It derives from ValueError so that callers that catch ValueError keep working.
    """
