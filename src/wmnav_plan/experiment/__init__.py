"""Running experiments in the simulator: the run configuration, one episode, evaluation over
an episodes file (runner and store), and what a run writes."""
