"""Policies as the evaluation and training both load them: specs, model files, policy io, residual agents.

Owns the table of stable-baselines3 algorithms (``algorithms``), what a learned policy sees and outputs
(``io``), residual agents on a built-in controller (``residual``) and the policy specs of the command lines
(``specs``). May import the controllers, the env package and everything below; the evaluation and the training
both sit on it, and neither imports the other.
"""
