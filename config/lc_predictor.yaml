# Parameters of the lc_predictor nodes (every key is declared in code with the same default;
# the defaults are defined once, in lc_predictor/stages/defaults.py and EstimatorConfig).
# Units are in the key names. Out-of-range values are refused at start-up with the valid range;
# all parameters are read-only at run time.
#
# QoS of every topic (inputs, outputs, lane_change_markers, /diagnostics) can be overridden per
# node, e.g. for a planner that wants the last frame on connecting:
#   qos_overrides:
#     /lane_change_predictions:
#       publisher: {reliability: reliable, durability: transient_local, depth: 1}

# The fused node (default of the launch file): objects in, predictions out, one callback.
pipeline:
  ros__parameters:
    marker_rate_hz: 2.0           # lane_change_markers per second at most, when subscribed
    lane_map_file: ''             # CommonRoad .xml or lane map .yaml: also take map_objects
    resample_input: true          # any input rate (5-30 Hz) onto the 0.1 s grid by the stamps
    adapter:
      lane_count: 6               # mainline lanes, 1 = leftmost
      lane_width_m: 3.66          # used to derive lanes from d when objects carry none
      ramp_lanes: 1               # extra lanes right of the mainline (on-ramp)
      target_selection: all       # all | host_range
      target_range_m: 150.0       # with host_range: targets within this distance of the host
      estimate_missing_rates: true  # causal lateral speed / acceleration where a tracker has none
    estimator:
      window_steps: 30            # 3 s of history at 0.1 s
      population: 12              # GA population per vehicle
      generations: 3              # GA generations per 0.1 s cycle (warm-started, then polished)
      seed: 0
      use_clustering: true        # eTS-guided bounds (the paper's method)
      refit_period: 2             # cycles between a vehicle's fits (its estimate held between)
      regime_steps: 3             # a window starts at a detected change of driving style; 0 = off
      politeness: 0.35            # MOBIL p
      b_safe_mps2: 4.0            # MOBIL safety: new follower's deceleration limit
      forget_after_s: 1.0         # drop a vehicle unseen for this long
      reset_after_gap_s: 10.0     # restart all state after a confirmed jump in time
    predictor:
      model_path: ''              # '' = the model shipped with the package
      min_history_steps: 10       # steps before a target is predicted (1 s)
      forget_after_s: 2.0
      max_pending_frames: 20      # (separate nodes only) frames waiting for characteristics
      predict_without_characteristics: false
      torch_threads: 1            # threads of the LSTM (BLAS for the .npz, torch for a .pt alone)
      alarm_decision: false       # true: maneuver = the alarm decision of <model>.alarm.json (few false alarms, late)

# The three-node graph (launch argument graph:=three_nodes), same settings.
tracker_adapter:
  ros__parameters:
    lane_count: 6
    lane_width_m: 3.66
    ramp_lanes: 1
    target_selection: all
    target_range_m: 150.0
    estimate_missing_rates: true
    lane_map_file: ''
    resample_input: true

estimator:
  ros__parameters:
    window_steps: 30
    population: 12
    generations: 3
    seed: 0
    use_clustering: true
    refit_period: 2
    regime_steps: 3
    politeness: 0.35
    b_safe_mps2: 4.0
    forget_after_s: 1.0
    reset_after_gap_s: 10.0

predictor:
  ros__parameters:
    model_path: ''
    min_history_steps: 10
    forget_after_s: 2.0
    max_pending_frames: 20
    predict_without_characteristics: false
    torch_threads: 1
    alarm_decision: false
    marker_rate_hz: 2.0
    lane_width_m: 3.66            # for marker positions, as the adapter's
