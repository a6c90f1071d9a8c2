# torchrl.collectors.Collector in this process (resumes exactly): the schema's (CollectorSchema).
defaults:
  - /schema/collector@_here_: single
  - _self_
