"""nyud.baselines: reference implementations of the thesis's methods behind one plugin interface."""
