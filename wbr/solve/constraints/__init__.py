"""Hard constraints of the per-frame QP, one module each."""
