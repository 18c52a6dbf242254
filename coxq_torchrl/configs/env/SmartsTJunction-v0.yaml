defaults:
  - _driving
  - _self_

name: SmartsTJunction-v0
# Traffic defaults: traffic_rate 1000 veh/h per stream, 2 main-road streams.
# Override on the command line, e.g. +env.kwargs.traffic_rate=0.0
