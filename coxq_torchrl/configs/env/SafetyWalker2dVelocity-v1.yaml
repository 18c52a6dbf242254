defaults:
  - _velocity
  - _self_

name: SafetyWalker2dVelocity-v1
