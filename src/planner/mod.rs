//! Scanning planner: regions, the Markov target model, Bayesian updates and the DP of chapter 5.
