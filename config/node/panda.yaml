# playfusion serve preset: Franka Emika Panda (fields: docs/serving.md "Node configuration").
# A ROS 2 params file: `--config FILE` or `--ros-args --params-file FILE`; `/**` applies to the node
# whatever its name and namespace (`-r __node:=`, `-r __ns:=`). Topics are relative and renamed
# with remaps, not here (docs/serving.md "Topics"). Any parameter can be overridden with `-p NAME:=VALUE`.
/**:
  ros__parameters:
    robot: panda
    arm_joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    gripper_joint_names: [panda_finger_joint1, panda_finger_joint2]   # width = sum of finger positions
    output: stream                  # stream: joint_command at control rate | trajectory: joint_trajectory per chunk and on holds | both
    control_rate_hz: 100
    status_rate_hz: 10
    diagnostics_rate_hz: 1
    max_obs_age_ms: 500             # older inputs: no new plans, the arm holds (watchdog)
    max_camera_joint_skew_ms: 100
    sampler: ddim                   # ddim | ddpm; a consistency student (playfusion distill) samples by consistency, its own steps unless this is `consistency`
    inference_steps: 10             # DDIM's K; with sampler: consistency, the student's steps (1-3)
    replan_margin_ms: 30            # added to the measured inference latency when scheduling re-plans
    fresh_frame_lookahead_ms: 100   # plan this much early when a new camera frame is in, so inference starts on a fresh frame; 0: exactly when due
    inference_delay_ms: 0              # hold each planned chunk this long before use: stands in for a slower computer when measuring blend modes
    max_instruction_bytes: 1024
    min_instruction_similarity: 0.7    # for a checkpoint without a calibrated decision: refuse steps farther than this (cosine, all-MiniLM-L6-v2) from every training instruction; -1 accepts all that are no negation or opposite (docs/serving.md "Instructions it cannot do")
    instruction_grounding: nearest_training_instruction   # condition on the nearest training instruction (same number of steps) | embedding: the instruction's own, as the paper (docs/instructions.md "Instruction grounding")
    completion:                        # with `serve --completion-detector`: when a step of a compound instruction ("A, then B") is done (docs/instructions.md "Sequences")
      threshold: 0.9                   # the detector's p(done) at or above this ...
      confirmations: 3                 # ... for this many planning decisions in a row, after at least one reading below it (0.97 for 6: fewer early moves, more missed ones; docs/instructions.md "The completion rule in closed loop")
      unasked_hold_s: 5.0              # a task no step asked for counts as done once it has looked done (p >= threshold) for this long in observation time: done tasks stay done, a passing look does not (docs/instructions.md "Unasked tasks")
    ready_pose:                        # with a completion detector: go here between the steps of a compound instruction, before the next is planned (docs/instructions.md "The ready pose between steps")
      between_steps: false             # true once joints_rad is where your play recordings start
      joints_rad: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]   # Franka's ready pose, in arm_joint_names order; inside the joint limits
      tolerance_rad: 0.1               # reached when every measured arm joint is this close
      gripper_width_m: null            # the gripper width there (m): null keeps the width; where play starts, so a step after a grasp does not begin with a closed hand
      speed_rad_s: 0.5                 # the joint with furthest to go moves at this speed (the limits still apply)
      settle_s: 0.0                    # hold the pose this long once reached, so the policy's observation window shows an arm at rest
      timeout_s: 8.0                   # plan the next step anyway after this long (an arm held by contact)
      retry_after_s: 0.0               # a step not seen done this long after the policy began it goes back here and starts over (0: never; docs/instructions.md "Trying a stuck step again")
      max_retries: 2                   # times one step starts over so; then the policy keeps at it
    stop_words: [stop, halt, freeze]   # an instruction containing one of these (after NFKC, any case) holds the arm; so does an empty one
    max_future_stamp_ms: 50        # clocks of the sensor computers may differ by this much
    max_image_pixels: 16777216      # frames over 4096x4096 are rejected from their header, before decoding
    window_grace_ms: 1000           # no observation window (camera/joint skew) for this long: STALE_INPUT, the arm holds
    start_pose_tolerance_rad: 0.005 # a stream never starts from a measured pose further outside the joint limits (OUT_OF_LIMITS)
    tracking: {enabled: true, max_error_rad: 0.2, max_duration_ms: 300, lag_ms: 50}   # a Franka tracks its commands to well under 0.2 rad
    exit_brake_timeout_s: 2         # SIGINT/SIGTERM, --run-for-s, a fault: brake to rest for at most this long, then exit
    dds_liveness_timeout_s: 3       # the node's own status not heard back for this long: FAULT, exit non-zero (0: off)
    warn_interval_s: 5
    use_sim_time: false
    language_model_dir: null       # all-MiniLM-L6-v2 folder; null: $PLAYFUSION_MINILM_DIR, then .venv
    continuous_replanning: false   # true: re-plan as soon as each plan arrives
    inference_threads: 1           # libtorch threads; leaves a core to the control loop
    realtime_priority: 80          # SCHED_FIFO priority of the control loop (0: normal scheduling)
    scheduler:
      blend: {mode: inpaint, overlap_s: 0.4}   # inpaint {overlap_s}: real-time chunking, the measured best (docs/realtime-chunking.md "Real-time chunking") | linear {window_s} | ensemble {decay} | none
      tracking_bandwidth_hz: 4.0
      max_chunks: 8
    workspace:                       # where the arm's links may be, checked by forward kinematics at the command path's last step (docs/workspace.md)
      enabled: false                   # set true once the box and planes below match the cell (they describe an arm on a table, base at the origin)
      urdf: panda                      # the bundled Panda / FR3 chain; or a URDF file of this arm
      tip_link: panda_hand_tcp
      box_min_m: [-0.95, -0.95, -0.05] # base frame, m: the arm's reach
      box_max_m: [0.95, 0.95, 1.3]
      box_links: [panda_link8, panda_hand_tcp]
      keep_out_planes: [0, 0, 1, 0]    # four numbers a plane: normal (into the allowed side) and d; allowed where n . p >= d + margin: the table top
      keep_out_margin_m: 0.02
      keep_out_links: [panda_link4, panda_link8, panda_hand_tcp]
      min_flange_radius_m: 0.0         # the flange's least distance from the base's vertical axis (0: none)
      flange_link: panda_link8
