; Fault: place's effect gives 'on' one argument; it takes two.
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types surface movable)
  (:predicates (handempty) (holding ?o - movable) (on ?o - movable ?s - surface))
  (:action place
    :parameters (?o - movable ?s - surface)
    :precondition (holding ?o)
    :effect (and (on ?o) (handempty) (not (holding ?o)))))
