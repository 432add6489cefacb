; Symbolic domain of R-LGP (paper Alg. 1, level 1) for a single-arm mobile manipulator (HSR, PR2).
; It covers the paper's tasks: pick-and-place and sorting (objects onto tables or trays) and
; table clearing (objects into a drawer that has to be opened and closed by its knob).
;
; There is no move action: the base is holonomic and driving is part of the motion that levels 2 and 3
; optimise, as in LGP. Every action is one kinematic switch (rlgp_planner.pddl_model.SWITCH_OF_ACTION).
;
; open_drawer and close_drawer RELEASE the knob when they finish (the hand is empty again): this gives the
; paper's table-clearing sequence take_knob, open_drawer, pick, drop, take_knob, close_drawer, where the knob
; is grasped a second time before closing. A drawer is named by itself; its knob is part of its geometry.
; A cabinet is a surface too: objects stand on its steps (the paper's stair-like cabinet).
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types table tray cabinet - surface
          movable drawer)
  (:predicates
    (handempty)
    (holding ?o - movable)
    (holding_knob ?d - drawer)
    (on ?o - movable ?s - surface)
    (in ?o - movable ?d - drawer)
    (open ?d - drawer)
    (closed ?d - drawer))

  (:action pick
    :parameters (?o - movable ?s - surface)
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (holding ?o) (not (handempty)) (not (on ?o ?s))))

  (:action place
    :parameters (?o - movable ?s - surface)
    :precondition (holding ?o)
    :effect (and (on ?o ?s) (handempty) (not (holding ?o))))

  ; Objects can only be dropped into an open drawer; nothing is picked back out of a drawer.
  (:action drop
    :parameters (?o - movable ?d - drawer)
    :precondition (and (holding ?o) (open ?d))
    :effect (and (in ?o ?d) (handempty) (not (holding ?o))))

  (:action take_knob
    :parameters (?d - drawer)
    :precondition (handempty)
    :effect (and (holding_knob ?d) (not (handempty))))

  (:action open_drawer
    :parameters (?d - drawer)
    :precondition (and (holding_knob ?d) (closed ?d))
    :effect (and (open ?d) (not (closed ?d)) (handempty) (not (holding_knob ?d))))

  (:action close_drawer
    :parameters (?d - drawer)
    :precondition (and (holding_knob ?d) (open ?d))
    :effect (and (closed ?d) (not (open ?d)) (handempty) (not (holding_knob ?d)))))
