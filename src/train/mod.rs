//! Training (paper sections 3-4, appendix hyperparameters): an imported play dataset in, a servable
//! checkpoint out. config.rs is `config/train/*.yaml`; learner.rs puts PlayFusion, the baselines and a
//! consistency student (distillation.rs, `playfusion distill`) behind one interface; ema.rs, state.rs (exact resume), validation.rs (held-out recordings),
//! metrics.rs (CSV and PNG) and run.rs (the loop) do the rest. The model never sees ROS or bags here:
//! batches come from data/batch.rs.

pub mod completion;
pub mod completion_tasks;
pub mod config;
pub mod data_parallel;
pub mod distillation;
pub mod ema;
pub mod fit;
pub mod learner;
pub mod metrics;
pub mod run;
pub mod state;
pub mod validation;
