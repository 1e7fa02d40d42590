"""Sequences on disk, the procedural scene generator, and training-pair sampling."""
