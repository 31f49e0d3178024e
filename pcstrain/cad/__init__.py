"""CAD accuracy comparison: register a measured cloud to a CAD mesh, measure point-to-mesh error."""
