"""KR 6-2 dynamics core (RNE, Euler-Lagrange, Pinocchio), dynamics_server and sim_robot."""
