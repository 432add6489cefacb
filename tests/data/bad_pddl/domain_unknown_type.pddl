; Fault: pick's parameter ?o has the type 'box', which is not declared.
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types surface movable)
  (:predicates (handempty) (holding ?o - movable) (on ?o - movable ?s - surface))
  (:action pick
    :parameters (?o - box ?s - surface)
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (holding ?o) (not (handempty)) (not (on ?o ?s)))))
