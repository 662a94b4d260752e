"""A restricted unpickler for data files: numpy arrays, numpy scalars and plain containers only.

``pickle.load`` runs whatever callable a file names, so a pickle from someone else can execute
code. :func:`load_data_pickle` resolves globals through an allow-list instead: the numpy
reconstruction callables an ``ndarray``/``dtype``/scalar needs, ``_codecs.encode`` (how
protocol-2 pickles store bytes), ``collections.OrderedDict`` and, on request, the scipy sparse
matrix classes (a SMPL ``.pkl`` body model's ``J_regressor``). Dicts, lists, tuples, sets, str,
bytes, numbers, bools and None need no global at all. Any other global (``os.system``,
``builtins.eval``, a class of some package) makes the load fail before anything is called, so
refusing a file never runs part of it.
"""

from __future__ import annotations

import io
import os
import pickle
from typing import Any

from wbr.errors import WbrError

#: (module, name) pairs every data pickle may reference: numpy arrays, dtypes and scalars, in the
#: module paths of numpy 1.x (numpy.core) and 2.x (numpy._core).
_NUMPY_GLOBALS: frozenset[tuple[str, str]] = frozenset(
    [
        (core, name)
        for core in ("numpy.core.multiarray", "numpy._core.multiarray")
        for name in ("_reconstruct", "scalar")
    ]
    + [(core, "_frombuffer") for core in ("numpy.core.numeric", "numpy._core.numeric")]
    + [("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode"), ("collections", "OrderedDict")]
)

#: scipy sparse matrices, as pickled by scipy 1.x (private modules) and older releases. Unpickling
#: one goes through ``copyreg._reconstructor`` (``object.__new__`` then a ``__dict__`` update).
_SPARSE_GLOBALS: frozenset[tuple[str, str]] = frozenset(
    [(mod, cls) for fmt in ("csc", "csr", "coo") for cls in (f"{fmt}_matrix",)
     for mod in (f"scipy.sparse.{fmt}", f"scipy.sparse._{fmt}", "scipy.sparse")]
    + [("copyreg", "_reconstructor"), ("builtins", "object"), ("__builtin__", "object")]
)


class UnsafePickleError(WbrError):
    """A pickle file references a global outside the allow-list (it is refused, never run)."""


class _DataUnpickler(pickle.Unpickler):
    def __init__(self, fh: io.BufferedIOBase, where: str, allowed: frozenset[tuple[str, str]]) -> None:
        super().__init__(fh)
        self._where = where
        self._allowed = allowed

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in self._allowed:
            raise UnsafePickleError(
                f"{self._where}: refused to load: the pickle references '{module}.{name}', which is not "
                "a numpy array or a plain container (dict, list, tuple, str, number); loading it could "
                "run code. Re-save the data as .npz (numpy.savez) or with plain types only"
            )
        return super().find_class(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self._where}: refused to load: the pickle uses persistent ids")


def load_data_pickle(
    path: str | os.PathLike[str],
    *,
    allow_sparse: bool = False,
    where: str | None = None,
    error: type[WbrError] = WbrError,
) -> Any:
    """Load a pickle that may hold only numpy arrays/scalars and plain containers.

    Args:
        path: the ``.pkl`` file.
        allow_sparse: also admit scipy sparse matrices (csc/csr/coo).
        where: name used in error messages (default: ``path``).
        error: the error class raised for a missing or unreadable file.

    Returns:
        The unpickled object (dicts, lists, tuples, numpy arrays, numbers, str ...).

    Raises:
        UnsafePickleError: the file references any other global; nothing of it was executed.
        error: the file is missing, truncated or not a pickle.
    """
    label = where or str(path)
    allowed = _NUMPY_GLOBALS | _SPARSE_GLOBALS if allow_sparse else _NUMPY_GLOBALS
    try:
        with open(path, "rb") as fh:
            return _DataUnpickler(fh, label, allowed).load()  # type: ignore[arg-type]
    except UnsafePickleError:
        raise
    except FileNotFoundError as exc:
        raise error(f"{label}: file not found") from exc
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError,
            KeyError, OSError, UnicodeDecodeError, ImportError) as exc:
        raise error(f"{label}: not a readable pickle ({type(exc).__name__}: {exc})") from exc
