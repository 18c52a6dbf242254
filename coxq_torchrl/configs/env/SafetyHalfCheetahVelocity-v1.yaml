defaults:
  - _velocity
  - _self_

name: SafetyHalfCheetahVelocity-v1
