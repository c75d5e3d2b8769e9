//! How a PTU-D46 moves: the axis dynamics (base speed, acceleration,
//! trapezoidal moves, pure velocity mode) and a unit of two axes. The
//! emulator runs it behind the protocol, and the simulated head runs it behind
//! its model link; it lives with the unit's driver so that both depend on the
//! PTU and never the PTU on the simulator.

pub mod axis;
pub mod unit;
