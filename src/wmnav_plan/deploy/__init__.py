"""Deployment: the brain (navigation stack) and the base (wheels, odometry, camera) as two
real-time processes over a ZeroMQ link. See docs/deploy.md.

- `schema`: the one versioned message schema (a JSON header plus raw numpy buffers).
- `link`: endpoints, socket options and CurveZMQ keys.
- `watchdog`: the base's rules for stopping the wheels.
- `base_server`: the base's real-time loop around any `BaseHardware` (the simulated base is
  `wmnav_sim.base`; a real base implements the same hardware protocol).
- `brain`: `LinkRobot`, the `Robot` over the link with its fast loop, and the real-time
  driver and executor the stack uses on it.
"""
