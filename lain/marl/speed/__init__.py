"""The learners' speed-ups, each tested against the plain torch or numpy it replaces: the
actors' tanh (tanh.py), one flat parameter tensor per network for Adam and clipping
(flat.py), a slot's per-task decisions in one compiled call (compiled_acting.py)."""
