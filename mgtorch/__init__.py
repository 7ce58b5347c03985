"""mgtorch: PyTorch-native data generation and imitation learning from few demonstrations."""

__version__ = "0.1.0"
