# One chunk of actions planned by the PlayFusion policy, with the discrete codes it went through.
# header.stamp is the observation time t_obs; action k is meant for t_obs + k * dt.
std_msgs/Header header
string instruction
# Index of the language code chosen by the policy's language VQ; -1 when that VQ is disabled.
int32 language_code
# U-Net bottleneck codes (one per bottleneck position) of the last denoising step; empty when disabled.
int32[] unet_codes
# Arm joints in action order; each action is these joint targets (rad) followed by the gripper width (m).
string[] joint_names
# The time between consecutive actions.
builtin_interfaces/Duration dt
uint32 horizon
uint32 action_horizon
uint32 action_dim
# horizon x action_dim targets, row-major; actions_layout says so for generic tools (dims "step" of
# size horizon and "action" of size action_dim, as std_msgs multi-arrays describe row-major data).
float64[] actions
std_msgs/MultiArrayLayout actions_layout
# Wall time the sampler took for this chunk.
builtin_interfaces/Duration inference_time
# The training instruction nearest to `instruction` (all-MiniLM-L6-v2 cosine similarity; NaN and
# empty when the checkpoint lists no training instructions).
string nearest_instruction
float64 instruction_similarity
# Real-time chunking (scheduler blend mode inpaint): the first frozen_steps actions were sampled equal to
# the chunk executing when this one was planned, the next overlap_steps guided toward it; 0 and 0 in the
# other modes and for a first chunk.
uint32 frozen_steps
uint32 overlap_steps
# Where this chunk met the stream when accepted: the jump (rad, largest joint) a plain switch would have
# made at the next tick, and the largest step between ticks within this chunk's own reference.
float64 seam_discontinuity_rad
float64 within_chunk_step_rad
# Which step of the instruction this chunk executes. With a completion detector (serve
# --completion-detector) a compound instruction ("A, then B") runs one step at a time: step is 0-based of
# steps, step_instruction the step's own text, done_probability the detector's p(done) of that step on
# this chunk's observation. Without a detector: step 0 of 1, the whole instruction, NaN.
uint32 step
uint32 steps
string step_instruction
float64 done_probability
