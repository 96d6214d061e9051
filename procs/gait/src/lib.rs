//! Gait planner: teleop command -> foot targets (body pose, tripod/ripple/wave gaits).
