//! Dataset statistics (graph degree, edge length, path length, instruction
//! length), computed the same way for a synthetic folder and the real files.
