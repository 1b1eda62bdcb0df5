"""Learning: sensor/anchor/image encoders, PROPRA pretraining and its baselines, the probes, and
the diffusion policy with its training (one process, or data-parallel under torchrun). Imports
`data`, `sim` and `utils`.
"""
