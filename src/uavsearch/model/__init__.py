"""The paper's model (sections 2-3 and 5.2.3) as pure functions: the Table 3 parameters (`params`),
the correlation kernel, detector, field of view and Bayesian belief update (`belief`, with its hot
loops in `kernels`), and the waypoint and lattice-path selection the planners use (`planning`,
`paths`)."""
