"""The site dashboard: every rig of the site at a glance, captures across rigs, remote operation with per-rig rights."""
