"""Gaussian-process residual models for the GP-NMPC: datasets from run logs, training, model files."""
