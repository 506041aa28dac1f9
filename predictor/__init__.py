"""Rodden-Stahl transient strip method: model files, AICs, state space, loci.

Pure numerics: nothing in this package does I/O beyond reading a model file.
"""
