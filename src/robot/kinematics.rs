//! Batched FK on the GPU (next).
