"""The learned prior (Annabi, Ma, Nguyen, HRI '24 Companion): a GAN-trained encoder-decoder.

Imports torch; nothing outside ``wbr.learn`` and ``wbr.priors.learned`` (lazily) imports this package,
so ``import wbr`` and the non-learned priors never load torch. See docs/learned-prior.md.
"""
