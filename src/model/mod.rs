//! The PlayFusion network in tch, one concept a file. In: normalised-by-the-policy observations
//! (images in [0, 1], joint state and actions in robot units, 384-d instruction embeddings).
//! Out: losses for training and chunks of H actions in robot units for serving. Knows nothing of ROS.

pub mod baselines;
pub mod completion;
pub mod conditioning;
pub mod config;
pub mod consistency;
pub mod conv1d;
pub mod derived_weight;
pub mod diffusion;
pub mod embedding_cache;
pub mod frame_cache;
pub mod group_norm_relu;
pub mod inference_mode;
pub mod inpainting;
pub mod instruction_acceptance;
pub mod instruction_check;
pub mod instruction_contrary;
pub mod instruction_index;
pub mod instruction_plan;
pub mod instruction_steps;
pub mod language_goal;
pub mod normalizer;
pub mod parameterisation;
pub mod policy;
pub mod prepacked_conv2d;
pub mod sentence_encoder;
pub mod serving_kernels;
pub mod tensor_ffi;
pub mod training_kernels;
pub mod unasked_tasks;
pub mod unet;
pub mod vision;
pub mod vq;
pub mod winograd_conv2d;
