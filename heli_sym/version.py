"""The package's version, importable from anywhere in the package without importing the API."""

__version__ = "0.1.0"
