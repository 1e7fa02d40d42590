"""Building blocks of the procedural scene generator: textures, sprites, trajectories, compositing."""
