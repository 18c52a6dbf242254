# @package _global_
# No preset: the algo and env groups as chosen.
