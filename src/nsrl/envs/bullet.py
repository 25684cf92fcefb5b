"""pybullet, imported without the build-time banner it writes to stderr.

nsrl's contract is one line on stderr for a user error, and pybullet prints ``pybullet build
time: ...`` to file descriptor 2 when it is first imported, so the import runs with fd 2 pointed
at ``/dev/null``.
"""

from __future__ import annotations

import os
from types import ModuleType


def import_pybullet() -> ModuleType:
    """The ``pybullet`` module, first imported with stderr silenced."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to guard
        import pybullet

        return pybullet
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet
