"""Hard constraints of the per-frame QP, one module each.

Importing the package imports every module in it, in name order, so each optional constraint
registers itself (``registry.register``): a new optional constraint is one new module here, named
in ``SolverConfig.extra_components``; neither the solver nor this file is edited.
"""

import importlib
import pkgutil

for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    importlib.import_module(f"{__name__}.{_module}")
