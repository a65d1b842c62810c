//! COSMO and DUET in burn: selective scans (fused, with hand-written
//! backward), the encoders and heads of DESIGN §5, training and inference.
pub mod scan;
