"""The walker and Control Suite benchmarks: training against wall-clock, returns, a video, the dm_control
agreement and throughput, and TD-MPC2 on the Control Suite tasks."""
