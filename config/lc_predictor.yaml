# Parameters of the lc_predictor nodes (every key is declared in code with the same default).
# Units are in the key names. Out-of-range values are refused at start-up with the valid range.
tracker_adapter:
  ros__parameters:
    lane_count: 6                 # mainline lanes, 1 = leftmost
    lane_width_m: 3.66            # used to derive lanes from d when objects carry none
    ramp_lanes: 1                 # extra lanes right of the mainline (on-ramp)
    target_selection: all         # all | host_range
    target_range_m: 150.0         # with host_range: targets within this distance of the host

estimator:
  ros__parameters:
    window_steps: 30              # 3 s of history at 0.1 s
    population: 24                # GA population per vehicle
    generations: 6                # GA generations per 0.1 s cycle (warm-started)
    seed: 0
    use_clustering: true          # eTS-guided bounds (the paper's method)
    politeness: 0.35              # MOBIL p
    b_safe_mps2: 4.0              # MOBIL safety: new follower's deceleration limit
    forget_after_s: 1.0           # drop a vehicle unseen for this long
    reset_after_gap_s: 10.0       # restart all state after a jump forward in time

predictor:
  ros__parameters:
    model_path: ''                # '' = the model shipped with the package
    min_history_steps: 10         # steps before a target is predicted (1 s)
    forget_after_s: 2.0
    max_pending_frames: 20        # frames waiting for their characteristics
    predict_without_characteristics: false
    torch_threads: 1              # intra-op threads of the LSTM (more spin-wait on a busy CPU)
