"""Hard constraints of the per-frame QP, one module each. Importing the package registers the
optional ones (``registry``): a new optional constraint is one new module, imported here."""

from wbr.solve.constraints import clearance as clearance
