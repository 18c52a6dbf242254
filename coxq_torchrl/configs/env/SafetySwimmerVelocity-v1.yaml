defaults:
  - _velocity
  - _self_

name: SafetySwimmerVelocity-v1
