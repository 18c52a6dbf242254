defaults:
  - _navigation
  - _self_

name: SafetyCarPush2-v0
kwargs:
  timestep: 0.01   # physics step in s, COX-Q's setting (Safety-Gymnasium: 0.004)
