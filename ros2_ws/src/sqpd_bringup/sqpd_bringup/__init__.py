"""The SQPD cell's parameters, launch files and the node graph they start (cell_graph)."""
