defaults:
  - _velocity
  - _self_

name: SafetyAntVelocity-v1
