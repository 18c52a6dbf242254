defaults:
  - _velocity
  - _self_

name: SafetyHumanoidVelocity-v1
