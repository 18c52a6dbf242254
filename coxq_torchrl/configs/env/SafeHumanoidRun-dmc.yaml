defaults:
  - _dmc_velocity
  - _self_

name: SafeHumanoidRun-dmc
