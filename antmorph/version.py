"""The version of antmorph (stored in every run's provenance and in each database it creates)."""

__version__ = "0.9.2"
