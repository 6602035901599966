"""Tracking on the map between and across intersections (beyond the paper)."""
