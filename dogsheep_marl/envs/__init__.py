"""The environments: the PettingZoo game and its single-agent Gymnasium views."""
