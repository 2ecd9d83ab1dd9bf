"""The paper's numbers (Tables I and II of "Model Predictive Control for Cooperative Hunting in Obstacle Rich and
Dynamic Environments"), in one place, for `hunt bench`'s table and plots. Keys: obstacle counts."""

COUNTS = (10, 20, 30, 40, 50)

# Table I: success percentage in static obstacle environments (30 s limit, 100 episodes per count)
TABLE_I = {
    "mpc": {10: 100, 20: 100, 30: 98, 40: 95, 50: 94},
    "orca": {10: 96, 20: 74, 30: 65, 40: 44, 50: 37},
}

# Table II: capture time (s) and path distance of all agents (m), mean and std, moving obstacles (60 s limit)
TABLE_II_TIME = {
    "mpc": {10: (11.7, 4.0), 20: (13.3, 5.1), 30: (14.2, 4.7), 40: (16.1, 5.2), 50: (17.8, 5.4)},
    "orca": {10: (12.4, 6.8), 20: (14.5, 6.2), 30: (15.8, 7.9), 40: (19.4, 11.0), 50: (22.8, 12.2)},
}
TABLE_II_DIST = {
    "mpc": {10: (16.3, 5.1), 20: (17.5, 5.4), 30: (18.8, 5.8), 40: (21.7, 6.1), 50: (22.6, 6.9)},
    "orca": {10: (16.6, 4.7), 20: (18.3, 5.9), 30: (20.6, 8.6), 40: (24.5, 10.1), 50: (25.7, 10.6)},
}
