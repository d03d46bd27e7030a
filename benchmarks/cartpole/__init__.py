"""The cart-pole benchmarks: the seed table, DDPG / TD3 and TD-MPC2 on the CPU bar."""
