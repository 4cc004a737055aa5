"""Command-line entry points: ``python -m scripts.<name>`` (thin: parse args, call packages)."""
