defaults:
  - _navigation
  - _self_

name: SafetyPointPush2-v0
kwargs:
  timestep: 0.005   # physics step in s, COX-Q's setting (Safety-Gymnasium: 0.002)
