defaults:
  - _dmc_velocity
  - _self_

name: SafeWalkerRun-dmc
