"""blocks.formation: the formation/consensus first stage (graph, law, LeafSystem). May
import core and the lower blocks sub-packages (control, vehicle, ...).
"""
