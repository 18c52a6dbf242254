defaults:
  - _driving
  - _self_

name: SmartsIntersection-v0
# Traffic defaults: traffic_rate 700 veh/h per stream, 3 crossing/oncoming streams.
# Override on the command line, e.g. +env.kwargs.traffic_rate=0.0
