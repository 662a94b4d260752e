"""The registry of priors: the one list of prior names, and the factory that builds them.

The CLI's ``--prior`` choices, the pipeline and the docs read ``PRIOR_NAMES`` from here. The
``learned`` prior's module imports torch, so it is imported only when that prior is asked for:
``import wbr`` and the other priors never load torch.
"""

from __future__ import annotations

from wbr.priors.base import Prior
from wbr.priors.copy import IkOnly, RotationCopy

#: The learned prior's name (its class lives in ``wbr.priors.learned``, which imports torch).
LEARNED = "learned"
#: Every prior name, in the order the CLI lists them.
PRIOR_NAMES: tuple[str, ...] = (IkOnly.name, RotationCopy.name, LEARNED)
#: The prior of ``wbr solve`` and ``wbr.pipeline.solve_clip`` when none is named.
DEFAULT_PRIOR = RotationCopy.name


def get_prior(name: str, model_path: str | None = None) -> Prior:
    """The prior called ``name`` (one of ``PRIOR_NAMES``); ``model_path`` is for ``learned``.

    Raises:
        ValueError: ``name`` is not in ``PRIOR_NAMES``.
    """
    if name == IkOnly.name:
        return IkOnly()
    if name == RotationCopy.name:
        return RotationCopy()
    if name == LEARNED:
        from wbr.priors.learned import LearnedPrior  # imports torch: only for this prior

        return LearnedPrior(model_path)
    raise ValueError(f"unknown prior '{name}'; expected one of {', '.join(PRIOR_NAMES)}")
