; Fault: the :parameters list of pick is never closed.
(define (domain rlgp-mobile-manipulation)
  (:requirements :strips :typing)
  (:types surface movable)
  (:predicates (handempty) (holding ?o - movable) (on ?o - movable ?s - surface))
  (:action pick
    :parameters (?o - movable ?s - surface
    :precondition (and (handempty) (on ?o ?s))
    :effect (and (holding ?o) (not (handempty)) (not (on ?o ?s)))))
