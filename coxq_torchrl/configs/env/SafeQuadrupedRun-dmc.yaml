defaults:
  - _dmc_velocity
  - _self_

name: SafeQuadrupedRun-dmc
