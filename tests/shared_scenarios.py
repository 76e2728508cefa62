"""Scenario data several test folders use (importable: tests/ is on sys.path through the
root conftest): thesis-ch2's designed gains as --set overrides, and a second 2-state system
the thesis never saw."""

GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")

# lightly unstable, coupled oscillator with other dropout bounds on each channel
SECOND = """
name = "second-system"
scheme = "dropout-output-feedback"
[system]
A = [[1.02, 0.1], [-0.05, 0.98]]
B = [[0.005], [0.1]]
C = [[1.0, 0.0]]
[sets]
W = { lower = [-0.002, -0.002], upper = [0.002, 0.002] }
V = { lower = [-0.005], upper = [0.005] }
X = { lower = [-4.0, -4.0], upper = [4.0, 4.0] }
U = { lower = [-5.0], upper = [5.0] }
[network]
sensor = { model = "bounded", tau = 3, T = 2 }
actuator = { model = "bounded", tau = 1, T = 4, p = 0.7 }
[design]
Q = [[1.0, 0.0], [0.0, 1.0]]
R = [[0.1]]
N = 12
K = [[-2.978, -3.3974]]
L = [[-0.3502], [-0.1513]]
[simulation]
x0 = [2.5, -1.0]
e0 = [0.01, -0.02]
steps = 40
seed = 7
disturbance = "worst"
"""
