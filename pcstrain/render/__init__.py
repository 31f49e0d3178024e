"""Figures: strain maps and plots, written off screen."""
