"""Learning: sensor/anchor/image encoders, PROPRA pretraining and its baselines, the probes, and
the diffusion policy with its training. Imports `data`, `sim` and `utils`.
"""
