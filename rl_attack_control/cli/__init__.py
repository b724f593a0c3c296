"""``rl-attack-control``: one thin module per verb over the library; nothing imports these."""
