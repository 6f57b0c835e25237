# One move per episode, distance 0.5-1 m, steepness 0.8-1.5 1/s, centre 4-8 s.
randomize_trajectory: {distance: [0.5, 1.0], steepness: [0.8, 1.5], center: [4.0, 8.0]}
