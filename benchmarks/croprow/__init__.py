"""The crop-row robot benchmarks: throughput, the PID table, the learned rows, a plot and a video."""
