"""Command-line entry points of the flight controller side."""
