"""Experiments that reproduce the package's claims; each writes CSV + PNG + a markdown table."""
