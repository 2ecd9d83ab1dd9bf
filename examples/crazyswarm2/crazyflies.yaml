# A Crazyswarm2 robot file, in Crazyswarm2's own format (crazyflie/config/crazyflies.yaml): hunt reads it as it is.
#   hunt world --source mocap --mocap-type mock --robots examples/crazyswarm2/crazyflies.yaml --check
#   hunt radio --robots examples/crazyswarm2/crazyflies.yaml
# hunt takes the enabled robots, in this order, as agents 0, 1, 2, ...; each is tracked as the rigid body of its
# name; initial_position is in the motion-capture frame. The rest is Crazyswarm2's and left alone. Alone, the
# file flies in a 4 x 4 m arena centred on the mocap origin, 1 m high, around the rigid body "target";
# hunt.toml beside it says otherwise (arena, height, target, obstacles).
fileversion: 3

robots:
  cf1:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E701
    initial_position: [-1.5, -1.5, 0.0]
    type: cf21
  cf2:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E702
    initial_position: [1.5, -1.5, 0.0]
    type: cf21
  cf3:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E703
    initial_position: [0.0, 1.5, 0.0]
    type: cf21
  cf4:
    enabled: false  # on the charger today
    uri: radio://0/80/2M/E7E7E7E704
    initial_position: [-1.5, 1.5, 0.0]
    type: cf21

robot_types:
  cf21:
    motion_capture:
      enabled: true
      marker: default_single_marker
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.8
      voltage_critical: 3.7

all:
  firmware_params:
    commander:
      enHighLevel: 1
    stabilizer:
      estimator: 2
      controller: 1
  broadcasts:
    num_repeats: 15
    delay_between_repeats_ms: 1
