"""Sequences on disk (the sequence directory format), video inputs, and simulating videos into sequences."""
