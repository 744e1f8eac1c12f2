"""Sweeps: grids of jobs run as Ray tasks (runner), keyed by what they depend on and stored as they
finish (store), so a re-run skips finished jobs and a killed sweep keeps a valid partial table."""
