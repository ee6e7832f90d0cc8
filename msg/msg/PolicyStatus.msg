# State of the playfusion policy node. The states are defined here only: the node's Rust enum is
# generated from these constants (build.rs).

uint8 WAITING_FOR_OBSERVATIONS=0
uint8 WAITING_FOR_INSTRUCTION=1
uint8 RUNNING=2
uint8 HOLDING=3
uint8 STALE_INPUT=4
# The instruction is too far from every training instruction (min_instruction_similarity): the arm holds.
uint8 REFUSED_INSTRUCTION=5
# use_sim_time and no /clock yet: nothing counts as fresh, nothing is commanded.
uint8 WAITING_FOR_CLOCK=6
# |commanded - measured| stayed above the tracking bound: the stream braked to rest and stopped; the
# next instruction starts again from the measured pose.
uint8 TRACKING_ERROR=7
# The measured pose is outside the joint limits: no stream is started from it.
uint8 OUT_OF_LIMITS=8
# Unrecoverable (inference thread died, DDS stopped delivering): the stream brakes, the node exits non-zero.
uint8 FAULT=9
# The workspace (node config `workspace`) stopped the arm: a step would have put a checked link past a
# boundary, so the stream braked to rest before it (last_error names the link, the boundary and the
# position); or the measured pose is outside it and no stream is started. A new instruction may move away.
uint8 WORKSPACE_LIMIT=10
# A managed node (serve --lifecycle) that is not active (unconfigured, inactive, or between states):
# instructions are refused and counted, the arm holds (`ros2 lifecycle set NODE activate`).
uint8 INACTIVE=11

# header.stamp: the node's clock (sim time with use_sim_time) when the status was taken.
std_msgs/Header header
uint8 state
string state_name
string instruction
string checkpoint
uint64 chunks_planned
# Wall time the sampler took for the last chunk.
builtin_interfaces/Duration last_inference_time
uint64 rejected_images
uint64 rejected_joint_states
uint64 rejected_instructions
uint64 watchdog_holds
string last_error
# The current instruction's nearest training instruction and its cosine similarity (empty and NaN
# until the planner has seen the instruction).
string nearest_instruction
float64 instruction_similarity
# Which step of the instruction the latest chunk executes. With a completion detector (serve
# --completion-detector) a compound instruction ("A, then B") runs one step at a time: step is 0-based of
# steps, step_instruction the step's own text, done_probability the detector's p(done) of that step on
# the latest chunk's observation. Without a detector: step 0 of 1, the whole instruction, NaN (and 0 of 0 before any plan).
uint32 step
uint32 steps
string step_instruction
float64 done_probability
# Tasks completed that no step of the instruction asked for (a burner lit on the way to the kettle), as
# the completion detector sees them: it watches every learned task while an instruction runs. The
# count is over the node's life; unasked_tasks names those of the current instruction, in order, by
# their first training instruction. Counted, not prevented; empty without a detector.
uint64 unasked_tasks_completed
string[] unasked_tasks
