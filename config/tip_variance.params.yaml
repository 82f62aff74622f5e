# Parameters of the tip_variance node (ros2 run mobman_ros tip_variance --ros-args --params-file THIS).
/**/tip_variance:  # the node in any namespace (launch namespace:=robot1, or -r __ns:=/robot1)
  ros__parameters:
    model_file: quarter_car_two_link.yaml   # a path, or the name of a bundled config
    # the inputs' names are relative: in a namespace (__ns:=/robot1) they are /robot1/joint_states and so on
    robot_description_topic: robot_description   # the URDF, for a chain model without urdf
    joint_states_topic: joint_states
    joint_prefix: ""               # before the model's joint names in the joint states (a driver's tf_prefix: left_)
    odom_topic: odom
    accel_topic: ""                # e.g. accel/filtered; empty: differentiate the odometry speed
    frame_id: ""                   # empty: base_footprint (wheeled) / base_link (non-wheeled)
    mode: transient                # or stationary
    publish_rate: 0.0              # 0: one output per JointState
    sigma_scale: 3.0
    marker_rate: 10.0
    marker_exaggeration: 10.0
    joint_timeout: 0.5
    odom_timeout: 0.5
    accel_time_constant: 0.1
    origin: [0.0, 0.0, 0.0]        # m, [x, y, z] of the model origin in frame_id
    pose_tolerance: 1.0e-4        # rad
    speed_tolerance: 0.0           # m/s; 0: every odometry speed as it is
    max_speed: 0.0                 # m/s; 0: the model's limits.max_speed, else 30
    max_accel: 0.0                 # m/s^2; 0: the model's limits.max_accel, else 20
    diagnostics_period: 1.0
    executor: events               # or single (the standard single-threaded executor)
    stamp_source: header           # or receive: inputs timed on arrival (drivers that leave stamps zero)
    input_depth: 5                 # messages of each input kept: behind, the node answers from the newest
    joint_backlog: 4               # answered one by one when at most this many wait; beyond, the oldest skipped
    tolerance: 0.0                 # m: the k-sigma vibration ~/speed_limit keeps and ~/settled waits for; 0: off
    sigma_level: 2.0
    measure: body                  # body | level | velocity
    speed_limit_period: 1.0        # s: recomputed at most this often, when the pose moved
    settled_hysteresis: 0.1        # ~/settled turns true below (1 - this) x tolerance, false above it
    settled_dwell: 0.5             # s below that before ~/settled turns true
    estimate_excitation: false     # estimate the road variance (wheeled) or the base's intensities from imu_topic
    imu_topic: base_imu            # sensor_msgs/msg/Imu where the model file's imu puts it, gravity included
    imu_frame_id: ""               # a message in another frame is rejected; empty: any
    excitation_window: 60.0        # s of IMU an estimate uses
    excitation_segment: 10.0       # s, its Welch segment
    excitation_overlap: 0.5        # of a segment shared with the next
    excitation_band_low: 0.0       # Hz, the fit's band (0: from 2 / excitation_segment)
    excitation_band_high: 0.0      # Hz (0: to 0.4 x the IMU's rate)
    excitation_period: 5.0         # s between estimates (a worker thread)
    excitation_max_age: 120.0      # s: an older estimate falls back to the model file's excitation
    excitation_max_relative_ci: 0.5  # used only if its 95 % interval is within +-this of it
    imu_noise_density: 0.0         # (m/s^2)/sqrt(Hz), subtracted
