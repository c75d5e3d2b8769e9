//! Explicit MPC: the multi-parametric generator (offline) and table evaluation (online).
