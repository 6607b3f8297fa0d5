# An iRobot Roomba of the 500 series with nominal values, before any calibration. Copy it and run
# `blindloc calibrate --robot roomba500 -o my-robot.yaml` to measure your own
# (docs/robot-profile.md says what each number is).
format: blindloc.robot/1
name: Roomba 500 (nominal)
model: roomba500
baud: 115200
radius: 0.17            # m: half of its 0.34 m diameter
sigma: 0.01             # rad: heading error each spin adds
spin_rate: null         # rad/s at drive_speed; null: 2 drive_speed / wheelbase (0.235 m)
spin_rate_sigma: 0.0    # rad/s: not measured
bias_sigma: 0.0         # spin rate's calibration residual, a fraction
drive_speed: 0.2        # m/s, commanded
speed_factor: 1.0       # measured / commanded drive speed
speed_sigma: 0.03       # a drive's speed error, a fraction of its duration
latency: 0.1            # s, start and stop
latency_sigma: 0.05     # s: until calibrated, anywhere in about 0..0.2 s
clock_resolution: 0.015 # s: the driver polls the bumper every 15 ms
