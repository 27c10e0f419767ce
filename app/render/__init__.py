"""Looking at a simulation: colours and cell meshes (scene_draw), GGUI offscreen and window viewers,
pictures and contact sheets (matplotlib-free numpy/PIL), and the orbiting camera."""
