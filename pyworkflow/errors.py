"""The project's exception types, one per way a command can end badly.

* :class:`UserError`: something the user can fix (a scene key, a file name, an
  option, the machine's memory).  The command line prints ``error: <message>`` on one
  line and exits 1 (``--debug`` adds the traceback).  :class:`pyworkflow.scene.SceneError`
  and :class:`PathFileError` are kinds of it.  It subclasses ``ValueError`` so that
  code written against the earlier ``ValueError`` still catches it.
* :class:`BlewUp`: a computation became unstable (non-finite values, a non-positive
  mass, lost atoms, energy rising under friction); the message names the setting to
  change.  Exit 3.
* :class:`Interrupted`: SIGINT or SIGTERM arrived; whatever could be kept was written
  (the message says where and how to continue).  Exit 2 ("not finished").
"""

from __future__ import annotations

import signal


class UserError(ValueError):
    """A bad input (scene, file, option, resources); the message names the key."""


class PathFileError(UserError):
    """A path file (or checkpoint) that is missing, unreadable or not a path file."""


class BlewUp(RuntimeError):
    """A computation blew up; the message names the setting to change."""


class Interrupted(Exception):
    """A signal stopped the computation after saving what it could."""

    def __init__(self, signum: int, message: str = ""):
        self.signum = int(signum)
        self.signame = signame(signum)
        super().__init__(message or f"interrupted by {self.signame}")


def signame(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:  # pragma: no cover
        return f"signal {signum}"
