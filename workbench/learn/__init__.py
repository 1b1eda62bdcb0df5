"""Learning: sensor/anchor/image encoders, PROPRA pretraining and its baselines, probes."""
