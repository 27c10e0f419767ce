"""Controlled fracture: grouping the bonds into a hierarchy (`grouping`) and turning a scene's
[fracture] settings and brittleness map into per-bond strengths (`strengths`)."""
