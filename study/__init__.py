"""What a study is and where it lives: configuration, on-disk layout, provenance, the CLI."""

__version__ = "0.1.0"
