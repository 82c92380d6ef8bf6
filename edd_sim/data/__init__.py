"""Datasets: the on-disk layout, generate (local and Ray backends), Detections files, info, sequences."""
