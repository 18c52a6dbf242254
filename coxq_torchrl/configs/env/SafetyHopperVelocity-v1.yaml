defaults:
  - _velocity
  - _self_

name: SafetyHopperVelocity-v1
