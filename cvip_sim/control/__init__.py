"""Controller synthesis for the CVIP 2 and its shaker table (thesis chapter 3)."""
