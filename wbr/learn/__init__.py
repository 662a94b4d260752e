"""The learned prior (Annabi, Ma, Nguyen, HRI '24 Companion): a GAN-trained encoder-decoder.

Layers, each importing only the ones above it:
- ``config`` (the frozen ``LearnConfig``) and ``features`` (the motion representation): numpy only,
  no torch, no pipeline;
- ``graph``, ``model``, ``losses``, ``checkpoint``: the networks and their files (torch);
- ``dataset``: corpus loading, robot targets through ``wbr.pipeline``, windows and split;
- ``train``, ``evaluate``, ``card``: training, the published evaluation protocol, the model card.

Outside this package only ``wbr.priors.learned`` (imported by the prior registry when the
``learned`` prior is asked for) and ``wbr train`` use the torch layers, so ``import wbr`` and the
other priors never load torch. See docs/learned-prior.md.
"""
