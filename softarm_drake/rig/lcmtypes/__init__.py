"""Generated LCM types (lcm-gen; see softarm_lcm.lcm)."""
