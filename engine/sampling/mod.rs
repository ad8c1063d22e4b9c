//! Whole sampling loops, planned once into one [`Program`](crate::gpu::Program) and run many
//! times with new inputs: DDPM for the motion model ([`ddpm`]), Euler flow matching for the
//! policy ([`flow`]). No readback between steps; one at the end.

pub mod ddpm;
pub mod flow;
