"""TP-GMM workbench: learning from demonstrations with partially observable task parameters."""

__version__ = "0.1.0"
