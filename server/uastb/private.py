"""Files only their owner may read: secrets written 0600 from their creation, trees made private.

The test bed's data (accounts database, recordings, secret key, XMPP account files, logs) is
its owner's alone: a training network's other users must not read a password hash, a session
recording or a key. These two helpers are the one way the project makes a file or a folder so.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path


def write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, mode 0600 from its creation (never readable by
    others, not even for a moment), replacing any file there."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def make_private_tree(root: Path) -> None:
    """Make ``root`` and everything under it its owner's alone (dirs 0700, files 0600): a tree
    left by an older version or written under another umask holds secrets and recordings.
    Symbolic links are left alone (never followed)."""
    os.chmod(root, 0o700)
    for folder, dirs, files in os.walk(root):  # (os.walk does not follow symlinks)
        for name, mode in [*((d, 0o700) for d in dirs), *((f, 0o600) for f in files)]:
            path = os.path.join(folder, name)
            with contextlib.suppress(OSError):  # e.g. a file renamed away meanwhile
                if not os.path.islink(path):
                    os.chmod(path, mode)
