"""The aircraft benchmarks: the scenarios and sweep, the 10-ms capacity and the learned pilots."""
