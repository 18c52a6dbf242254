defaults:
  - _driving
  - _self_

name: SmartsOvertaking-v0
# Traffic defaults: traffic_rate 600 veh/h in the overtaking lane, leader_speed 4 m/s.
# Override on the command line, e.g. +env.kwargs.traffic_rate=0.0
