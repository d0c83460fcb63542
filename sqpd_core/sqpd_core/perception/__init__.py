"""Perception: point-cloud preprocessing, segmentation and superquadric recognition."""
