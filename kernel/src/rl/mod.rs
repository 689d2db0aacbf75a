//! Reinforcement-learning core: replay rings, the TD3 learner, the PID Lagrangian.
