; Fault: pick's precondition negates an atom, but :negative-preconditions is not required.
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types surface movable)
  (:predicates (handempty) (holding ?o - movable) (on ?o - movable ?s - surface))
  (:action pick
    :parameters (?o - movable ?s - surface)
    :precondition (and (not (holding ?o)) (on ?o ?s))
    :effect (and (holding ?o) (not (handempty)) (not (on ?o ?s)))))
