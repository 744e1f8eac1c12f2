"""The task, in pure numpy/scipy: LASA shapes (lasa), their map into the arm's workspace (workspace),
two-link kinematics (kinematics), smooth references (reference) and the learner's state (state)."""
