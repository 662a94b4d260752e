"""Reading ``.npz`` / ``.npy`` files: every failure becomes one error naming the file.

numpy and zipfile report a damaged, truncated or foreign file with many exception types;
``npz_errors`` turns them into the reader's own ``WbrError`` subclass (nothing is ever
unpickled: readers open files with ``allow_pickle=False``).
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from wbr.errors import WbrError

#: What numpy and zipfile raise on a file that is not a readable npz (or on a missing key).
READ_ERRORS = (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError, TypeError, IndexError)


@contextmanager
def npz_errors(where: str, error: type[WbrError], what: str) -> Iterator[None]:
    """Within the block, a missing file or a read failure raises ``error`` naming ``where``
    ("file not found", "not a readable <what> (...)"); ``error`` itself passes unchanged."""
    try:
        yield
    except error:
        raise
    except FileNotFoundError as exc:
        raise error(f"{where}: file not found") from exc
    except READ_ERRORS as exc:
        raise error(f"{where}: not a readable {what} ({exc})") from exc


def require_keys(data: Any, keys: Sequence[str], where: str, error: type[WbrError], what: str) -> None:
    """Raise ``error`` naming the missing keys when the open npz ``data`` lacks any of ``keys``."""
    missing = [k for k in keys if k not in data.files]
    if missing:
        raise error(f"{where}: missing key(s) {missing}; {what} needs {list(keys)}, found {data.files}")
