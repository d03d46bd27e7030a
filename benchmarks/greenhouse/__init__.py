"""The greenhouse benchmarks: seasons/s, the season table and the learned growers."""
