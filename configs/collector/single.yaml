# torchrl.collectors.Collector in this process (resumes exactly).
kind: single
frames_per_batch: 10
