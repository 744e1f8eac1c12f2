"""M1 (SKEL) on the LASA leave-one-out protocol: folds and scoring (protocol), SKEL training (skel),
LKIS/SOC (baselines), batched runner (runner), method registry (methods), command line (benchmark),
paired comparison (compare) and Fig. 3 (fig3)."""
