"""The command-line tools beside the node: replay, re-simulation, report and parameter sweeps."""
