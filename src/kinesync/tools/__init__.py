"""Tools around the method, not steps of it: the built-in demo, synthetic 3D video, the
simulated-separate-capture benchmark and keyframe suggestions."""
