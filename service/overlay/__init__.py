"""The rerun overlay: measured modes against the predicted loci (``writer``, ``loci``)."""
