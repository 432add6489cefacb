; Fault: the action 'push' has no kinematic switch, so the geometric levels could not handle it.
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types surface movable)
  (:predicates (handempty) (on ?o - movable ?s - surface))
  (:action push
    :parameters (?o - movable ?from - surface ?to - surface)
    :precondition (and (handempty) (on ?o ?from))
    :effect (and (on ?o ?to) (not (on ?o ?from)))))
