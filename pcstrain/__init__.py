"""pcstrain."""
