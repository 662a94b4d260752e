"""Where the example scripts find the mocap corpus: an argument, else the environment variable WBR_MOCAP_DIR.

The corpus is not shipped (its licences allow research use, not redistribution in bulk). Point
WBR_MOCAP_DIR at the directory that holds ``cmu/`` (CMU BVH files) and ``bandai-namco-1/``
(Bandai Namco BVH files), e.g. ``export WBR_MOCAP_DIR=~/data/mocap``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import NoReturn

ENV_VAR = "WBR_MOCAP_DIR"


def _fail(message: str) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def mocap_dir(given: str | os.PathLike[str] | None = None, sub: str = "") -> Path:
    """The corpus directory (or its ``sub`` folder): ``given`` if set, else ``$WBR_MOCAP_DIR/sub``.

    Exits with status 2 and a message naming what is missing when neither is set or the
    directory does not exist (a script cannot run without its data).
    """
    if given is not None:
        path = Path(given).expanduser()
    else:
        root = os.environ.get(ENV_VAR)
        if not root:
            _fail(
                f"no mocap corpus: pass its directory, or set {ENV_VAR} to the directory holding "
                f"cmu/ and bandai-namco-1/ (e.g. export {ENV_VAR}=~/data/mocap)"
            )
        path = Path(root).expanduser() / sub
    if not path.is_dir():
        origin = "given" if given is not None else f"from {ENV_VAR}"
        _fail(f"mocap directory {path} ({origin}) does not exist")
    return path
