"""What the inputs allow: MLP ceilings on the history and goal (`autotraces-ceiling`), and on the simulator's
privileged perception too, their fit, saving and loading."""
