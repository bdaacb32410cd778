"""LLM action planning (the paper's GPT-4-turbo planner): a prompt in three parts built from code,
a strict JSON reply restating the scene and listing the actions, constrained decoding where the
backend has it, independent validation of every reply, and the cross-check feedback turn.

Backends (registered in ``nvp_hri.planning.PLANNERS``): ``openai`` (any OpenAI-compatible server)
and ``local`` (llama-cpp-python with a GGUF, SmolLM2-135M-Instruct by default). Both need
``pip install 'nvp-hri[llm]'``; nothing here is imported by ``import nvp_hri``.
"""
