"""Research on the clusterings: the experiments, the robustness checks and the segment map."""
