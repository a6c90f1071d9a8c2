# torchrl.collectors.MultiSyncCollector: one env per worker process.
# A resumed run restarts the games that were in progress.
kind: multisync
frames_per_batch: 20
workers: 2
