# No scalar logs (results.json and the learning curve are still written).
defaults:
  - /schema/logger@_here_: default
  - _self_
backend: none
