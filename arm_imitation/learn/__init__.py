"""Learning policies from demonstrations: tensors from demos (dataset), settings and run config
(config), the policy registry (policies: m2, bc), training (training), resume (loop), checkpoints
(checkpoint), scores on the data (metrics) and the deployed numpy policy (deploy)."""
