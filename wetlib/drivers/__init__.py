"""What drives many runs: parameter studies (make, Slurm), the bench and its peers,
the work-precision and stability sweeps, the published laws they compare with, the demo."""
