"""Parameters and launch files of the SQPD cell (no code of its own)."""
