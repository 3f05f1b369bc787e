"""The paper's learning rules as tensor functions and TorchRL modules: the task's reinforcement and
failure (``task``), TTD(λ, m) (``ttd``), the GA operators (``ga``), the scripted controllers
(``controllers``), the policies (``policy``), the fuzzy support module (``advice``); above them the task
as a TorchRL env (``env``: :class:`Nomad200Env`) and the GA's TorchRL collector (``ga_collector``)."""
