"""The paper's experiments: M1 on LASA (m1), the closed-loop study on the arm (closed_loop), the
Fig. 6 scalability study (scalability, scalability_study), the full reproduction (reproduce), and
the M2/BC training matrix and degeneracy ablation."""
