"""The environments: options, the observation table, the task's laws, the core, the single and vector envs.

Owns what an env is: its keyword arguments (``options``), the observation's fields (``observation``), the laws
of the task as functions of arrays (``laws``), the state of N envs (``core``), the Gymnasium single env
(``single``), the native batched vector env (``vector``) and its stable-baselines3 adapter (``sb3_vec_env``).
May import ``kinematics``, ``robots``, ``tasks``, ``realism`` and ``sim``; nothing above (controllers, policies,
imitation, evaluation, training).
"""
