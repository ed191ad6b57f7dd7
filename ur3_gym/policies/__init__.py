"""Policies as the evaluation and training both load them: specs, model files, policy io, residual agents.

Owns what a model file says about its policy (``metadata``: the saved keys, read once), the table of
stable-baselines3 algorithms (``algorithms``), what a learned policy sees and outputs (``io``), residual agents on a
built-in controller (``residual``) and the policy specs with the registry of their kinds (``specs``). May import the
controllers, the env package and everything below; the evaluation and the training both sit on it, and neither
imports the other.
"""
