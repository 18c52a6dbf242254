defaults:
  - _speed_limit
  - _self_

name: SpeedLimitChain-v0
