"""Examples of bringing your own agent to ur3_gym: an skrl agent, a plain torch policy file, a plugin controller."""
