"""m2hri-edge: an offline multimodal multi-agent framework for personalized human-robot interaction.

The data path, one subpackage per stage::

    perception -> memory (recall) -> coordination -> planning -> twin (validate) -> bridge -> nao_client

Importing this package needs only numpy and the standard library; the model stacks (llama.cpp,
torch, faiss, pybullet, zmq) are imported lazily by the factories that need them.
"""

__version__ = "0.1.0"
