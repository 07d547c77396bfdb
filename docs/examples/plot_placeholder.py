"""
The paper's robot
=================

The paper's model, from its compiled kernels (a placeholder example).
"""

import numpy as np

import dualarm

model = dualarm.load_model()
q = np.zeros(9)
print(model.mass_matrix(q).shape)
