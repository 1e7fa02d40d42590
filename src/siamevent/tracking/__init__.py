"""Trackers: the shared interface, and the SiamEvent online tracker."""
