"""Planning: push action sampling (appendix D.1/D.3), costs, grasps and MPC."""
