//! MπNets (Fishman et al. 2022), the baseline, on the same engine
//! (spec-models §3 with the validation box's corrections): a pointnet2-style
//! encoder — FPS 512 and 128 with pointnet2_ops' rules, ball queries of 128
//! (r 0.05, 0.3), [(p_j − c_i)/r, x_j] through 1×1 convs with LeakyReLU(0.01),
//! max pooling, a group-all SA3 on absolute xyz — then fc layers with
//! GroupNorm(16), the joint encoder, concatenation and the decoder.

pub mod config;
pub mod forward;
pub mod weights;

pub use config::MpiNetsConfig;
pub use forward::MpiNets;
pub use weights::MpiNetsWeights;
