//! Inverse kinematics: foot targets -> 30 joint angles.
