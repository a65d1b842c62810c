//! Building blocks shared by COSMO, DUET and the ablations.

pub mod attention;
pub mod ssm;
