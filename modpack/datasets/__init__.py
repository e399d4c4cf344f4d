"""Datasets: reading what the recorder wrote (recording/layout.py's format, nothing else of
it), checking it, resampling streams onto one clock, and exporting to other layouts."""
