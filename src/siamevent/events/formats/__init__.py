"""One decoder per file format; :mod:`siamevent.events.io` picks between them by extension."""
