"""The procedural scene generator: textures, sprites, trajectories and compositing rendered
through the simulator into tracking scenes (``generator``). It writes sequences in the format of
:mod:`siamevent.data.sequence`, which it imports; nothing in ``siamevent.data`` imports it."""
